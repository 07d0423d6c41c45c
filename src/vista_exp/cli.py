"""The Hydra command wrapper shared by vista-train, vista-demos and vista-eval."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable

import hydra
from omegaconf import DictConfig

from vista_exp import CONF_DIR
from vista_exp.errors import VistaError, environment_error, exit_with


def hydra_command(config_name: str, run: Callable[[DictConfig], object], command: str) -> Callable[[], None]:
    """A console entry point composing conf/<config_name>.yaml. The composed config is validated first
    (validate.py: `command` is train, run, demos, eval or annotate); user errors become one message, exit 2
    (caught inside Hydra's handler, which would otherwise print a traceback), and the job's output folder
    loses what this command created in it (outputs.OutputGuard, in every command's hydra.callbacks).
    A key the schema lacks or a value of the wrong type stops Hydra while it composes, before any job runs:
    that error becomes the same kind of message (schema.composition_error)."""
    from vista_exp.distributed import rank_from_env
    from vista_exp.outputs import discard_job_output
    from vista_exp.schema import composition_error
    from vista_exp.validate import validate

    def give_up(err: VistaError) -> None:
        # ranks > 0 share rank 0's job folder: only rank 0 tidies it
        if rank_from_env() == 0 and not getattr(err, "keeps_output", False):
            discard_job_output()
        exit_with(err)

    started = []  # set once a job runs: an error before that is the composition's

    @hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name=config_name)
    def job(cfg: DictConfig) -> None:
        started.append(True)
        try:
            validate(cfg, command)
            run(cfg)
        except VistaError as err:
            give_up(err)
        except KeyboardInterrupt as err:  # Ctrl-C (or SIGTERM in an evaluation): no traceback; finished work stays
            from vista_exp.workers import SIGTERM_EXIT, Terminated

            stopped = isinstance(err, Terminated)
            print(
                f"{'stopped by SIGTERM' if stopped else 'interrupted'}: run the same command again to resume "
                "(finished stages, shards and episodes are kept)",
                file=sys.stderr,
            )
            sys.exit(SIGTERM_EXIT if stopped else 130)
        except Exception as err:
            machine = environment_error(err)  # a full disk, a read-only folder: one message, like a user error
            if machine is not None:
                give_up(machine)
            # Hydra's multirun keeps a failed job's error until the whole sweep has run: say so now
            from hydra.core.hydra_config import HydraConfig
            from hydra.types import RunMode

            if HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN:
                print(
                    f"error: this job failed ({type(err).__name__}: {err}); the sweep goes on with the next job "
                    "and raises this error when all have run",
                    file=sys.stderr,
                    flush=True,
                )
            raise

    def main() -> None:
        # Hydra prints its own errors and exits 1 unless HYDRA_FULL_ERROR is set; set, they reach this frame
        full_error = os.environ.get("HYDRA_FULL_ERROR")
        os.environ["HYDRA_FULL_ERROR"] = "1"
        try:
            job()
        except Exception as err:
            translated = None if started else composition_error(err, command)
            if translated is None:
                raise
            exit_with(translated)
        finally:
            if full_error is None:
                os.environ.pop("HYDRA_FULL_ERROR", None)
            else:
                os.environ["HYDRA_FULL_ERROR"] = full_error

    return main
