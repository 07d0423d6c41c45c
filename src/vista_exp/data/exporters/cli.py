"""`vista-export FORMAT STORE OUT`: write an episode store in another project's dataset format.

FORMAT: lerobot (a LeRobot v3.0 dataset that LeRobot 0.4's LeRobotDataset(root=OUT) opens). OUT must not
exist yet: an export never touches an existing folder, and a failed one leaves nothing.
"""

from __future__ import annotations

import argparse

from vista_exp.errors import exit_on_user_error


@exit_on_user_error
def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("format", choices=["lerobot"])
    p.add_argument("store", help="an episode store folder")
    p.add_argument("out", help="the new dataset folder")
    p.add_argument("--fps", type=float, default=None, help="frames per second (default: the store's simulator's control rate)")
    a = p.parse_args(argv)
    from vista_exp.data.exporters.lerobot import export_lerobot

    out = export_lerobot(a.store, a.out, fps=a.fps)
    print(f"exported {a.store} as a LeRobot v3.0 dataset into {out}")


if __name__ == "__main__":
    main()
