"""vista-report renders the paper's layouts and figures from a fixture results folder."""

import json
import sys
from pathlib import Path

import clis

BIN = Path(sys.executable).parent


def write_job(folder: Path, method: str, suite: str, rhc: int, successes: int, gamma=0.1, stages=(), vc_level=1.0):
    folder.mkdir(parents=True)
    episodes = [
        {
            "task": "t",
            "seed": i,
            "success": i < successes,
            "steps": 10,
            "blind": False,
            "vc": [[vc_level * (2.0 if i < successes else 1.0)] * 56] * 3,
        }
        for i in range(10)
    ]
    result = {
        "success_rate": successes / 10,
        "ci95": [0.0, 1.0],
        "suite": suite,
        "rhc": f"8-{rhc}",
        "horizon": 8,
        "per_task": {"t": {"success_rate": successes / 10, "successes": successes, "episodes": 10, "ci95": [0, 1]}},
        "variants": {"policy": {"success_rate": successes / 10, "ci95": [0.0, 1.0]}},
        "episodes": episodes,
        "pipeline": {
            "stages": list(stages),
            "settings": {"experiment": method, "gamma": gamma, "distill_loss": "cosine", "head": "discrete", "execute_horizon": rhc},
        },
    }
    (folder / "results.json").write_text(json.dumps(result))


def test_report_renders_tables_and_figures(tmp_path):
    art = tmp_path / "artifacts"
    stages = []
    for i, (key, name, view) in enumerate([("stage0", "sft", "plain"), ("stage1", "track_dpo", "track"), ("stage2", "distill", "plain")]):
        a = art / f"{key}-{name}-abc"
        a.mkdir(parents=True)
        (a / "visual_conditioning.json").write_text(
            json.dumps({"view": view, "action_dim": 7, "curves": [{"step": 5, "vc": [0.1 * (i + 1)] * 56}]})
        )
        stages.append({"stage": key, "name": name, "artifact": str(a), "trained": True})
    runs = tmp_path / "runs"
    n = 0
    for suite, base in (("libero_spatial", 7), ("libero_object", 8)):
        for rhc in (4, 8):
            write_job(runs / str(n), "openvla_8step", suite, rhc, base, stages=stages[:1])
            n += 1
            for gamma, extra in ((0.01, 0), (0.1, 1)):
                write_job(runs / str(n), "vista", suite, rhc, base + extra, gamma=gamma, stages=stages, vc_level=2.0)
                n += 1
    proc = clis.run([str(BIN / "vista-report"), str(runs)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    md = (runs / "report.md").read_text()
    assert "| Method | Spatial | Object | Mean |" in md
    assert "| vista (gamma=0.1) | 80.0 (+10.0) | 90.0 (+10.0) | 85.0 (+10.0) |" in md  # the LIBERO layout at 8-4
    assert "gamma=0.01" in md and "Plan-Execute" in md
    tex = (runs / "report.tex").read_text()
    assert tex.count(r"\begin{tabular}") >= 4
    for png in ("success_rates", "vc_per_token", "vc_success_failure", "vc_per_stage"):
        assert (runs / f"{png}.png").stat().st_size > 1000, png


def test_report_on_an_empty_folder_says_what_to_run(tmp_path):
    proc = clis.run([str(BIN / "vista-report"), str(tmp_path)], capture_output=True, text=True)
    assert proc.returncode == 2 and "vista-run" in proc.stderr


def test_latex_escapes_every_special_character():
    from vista_exp.report.tables import latex_escape

    assert latex_escape("my_run#2 (50%) & $x^2$ {a} ~b \\c") == (
        r"my\_run\#2 (50\%) \& \$x\textasciicircum{}2\$ \{a\} \textasciitilde{}b \textbackslash{}c"
    )
