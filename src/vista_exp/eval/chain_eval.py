"""vista-eval with a chain protocol (eval=libero_chains, eval=calvin): long-horizon chains of subtasks.

The chains come from eval.chains_file, or are the first eval.chains of eval.chains_drawn chains drawn from the
simulator's symbolic world (eval/chains.py: CALVIN's world and draw for calvin, whose 1000 ship with the
package, and the scene's tasks for a LIBERO-90 scene). Each chain is played in one
simulator without a reset between its subtasks; the policy (a trained policy folder, or `expert` for the
scripted planner where it can do the subtasks) runs with receding-horizon control, its queue emptied at
each subtask. Every finished chain is appended to chains.jsonl (one flushed line) and a re-run plays only
the chains that are not there; results.json and results.md give success at 1..L in a row and the average
length with its bootstrap interval, in the paper's CALVIN table layout.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from vista_exp.envs.chains import Chain
from vista_exp.eval.chains import ChainResult, chain_scores, evaluation_chains, play_chain, read_chains, write_chains
from vista_exp.eval.episodes import ResultLog
from vista_exp.eval.expert import ScriptedExpert, is_expert
from vista_exp.eval.protocol import RecedingHorizonPolicy
from vista_exp.fileio import atomic_path, write_json


def chain_env_class(e: DictConfig):
    """The chain adapter an eval config names (eval.env: a class with from_eval(eval config, render size))."""
    from vista_exp.plugins import located

    example = "vista_exp.envs.libero_chains.LiberoChainEnv"
    return located(e.env, "eval.env", "a chain adapter (a class with from_eval)", example, lambda cls: hasattr(cls, "from_eval"))


def plan_chains(e: DictConfig, world) -> list[Chain]:
    if e.get("chains_file"):
        return read_chains(e.chains_file, world)[: int(e.chains)]
    return evaluation_chains(world, n=int(e.chains), drawn=int(e.chains_drawn), length=int(e.chain_length), seed=int(e.chains_seed))


class ChainsFile(ResultLog):
    """chains.jsonl: one line per finished chain under the evaluation's settings key; resumable."""

    def __init__(self, path: Path, settings: str):
        super().__init__(path, settings, "chains")

    def resume(self) -> dict[int, ChainResult]:
        done = {}
        for row in self.read():
            done[int(row["number"])] = ChainResult(int(row["number"]), tuple(row["tasks"]), tuple(row["successes"]), tuple(row["steps"]))
        if self.path.exists():
            self.rewrite(done.values())  # drop a cut last line
        return done


def controller_for(policy, env, execute_horizon: int):
    """controller(task, instruction) -> act(image) -> action, fresh for every subtask."""
    if is_expert(policy):

        def expert(task: str, instruction: str):
            planner = env.expert(task, getattr(env, "earlier", ()))
            return lambda image: planner({})

        return expert
    return lambda task, instruction: RecedingHorizonPolicy(policy, instruction, execute_horizon)


def run_chain_eval(cfg: DictConfig) -> dict:
    from tqdm import tqdm

    e = cfg.eval
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    expert = is_expert(str(cfg.policy))
    if expert:
        policy, render = ScriptedExpert(), int(e.render_size or 128)
    else:
        from vista_exp.models import load_policy
        from vista_exp.models.policy import policy_info
        from vista_exp.planning import base_path, eval_device, render_size

        info = policy_info(Path(str(cfg.policy))).get("data", {})
        render = render_size(info, e.render_size)
        from vista_exp.models.decoding import compile_for_evaluation

        policy = load_policy(str(cfg.policy), device=eval_device(str(e.device)), base_path=base_path(cfg))
        chunks = int(e.chains) * int(e.chain_length) * -(-int(e.steps_per_subtask) // int(e.execute_horizon))
        compile_for_evaluation(policy, e.compile, chunks, 1, False)  # chains are played one at a time, without VC
    env = chain_env_class(e).from_eval(e, render)
    try:
        env.render = not expert  # the planner reads the simulator's state, not images
        chains = plan_chains(e, env.world)
        write_chains(chains, out / "chains.json")
        settings = hashlib.sha256(
            json.dumps([str(cfg.policy), OmegaConf.to_container(e, resolve=True), render], sort_keys=True, default=str).encode()
        ).hexdigest()[:16]
        log = ChainsFile(out / "chains.jsonl", settings)
        done = log.resume()
        if done:
            print(f"evaluation: resumed after {len(done)} finished chain(s) in {log.path}, {len(chains) - len(done)} to play")
        control = controller_for(policy, env, int(e.execute_horizon))
        bar = tqdm(total=len(chains), initial=len(done), desc="chains", unit="chain")
        for number, chain in enumerate(chains):
            if number in done:
                continue
            result = play_chain(env, chain, number, control, int(e.steps_per_subtask))
            log.append(result)
            done[number] = result
            bar.update(1)
            scores = chain_scores([r.length for r in done.values()], int(e.chain_length), resamples=200)
            bar.set_postfix(avg_len=f"{scores.average_length:.2f}")
        bar.close()
    finally:
        env.close()
    horizon = int(policy.horizon)
    return write_results(cfg, [done[n] for n in range(len(chains))], int(e.chain_length), out, horizon)


def write_results(cfg: DictConfig, results: list[ChainResult], length: int, out: Path, horizon: int) -> dict:
    scores = chain_scores([r.length for r in results], length)
    per_task: dict[str, list[int]] = {}
    for r in results:
        for task, ok in zip(r.tasks, r.successes):
            per_task.setdefault(task, [0, 0])
            per_task[task][0] += int(ok)
            per_task[task][1] += 1
    report = {
        "protocol": "chains",
        "simulator": chain_env_class(cfg.eval).name,
        "scene": cfg.eval.get("scene"),
        "policy": str(cfg.policy),
        "horizon": horizon,
        "chains": scores.chains,
        "chain_length": length,
        "success_at": list(scores.success_at),
        "average_length": scores.average_length,
        "average_length_ci95": list(scores.interval),
        "steps_per_subtask": int(cfg.eval.steps_per_subtask),
        "execute_horizon": int(cfg.eval.execute_horizon),
        "per_task": {t: {"successes": s, "played": n} for t, (s, n) in per_task.items()},
    }
    write_json(out / "results.json", report)
    header = "| policy | " + " | ".join(str(k) for k in range(1, length + 1)) + " | avg. len |"
    folder = Path(str(cfg.policy))
    label = folder.parent.name if folder.name == "policy" and folder.parent.name else folder.name  # …/<job>/policy -> <job>
    row = (
        f"| {label} | "
        + " | ".join(f"{100 * s:.1f}" for s in scores.success_at)
        + f" | {scores.average_length:.2f} [{scores.interval[0]:.2f}, {scores.interval[1]:.2f}] |"
    )
    table = (
        f"## Chains ({report['simulator']}{', ' + str(cfg.eval.scene) if cfg.eval.get('scene') else ''}): {scores.chains} chains "
        f"of {length}, {cfg.eval.steps_per_subtask} steps per subtask\n\nsuccess (%) at 1..{length} subtasks in a row, and the "
        f"average length [bootstrap 95% interval]\n\n{header}\n|---|" + "---:|" * (length + 1) + f"\n{row}\n"
    )
    with atomic_path(out / "results.md") as tmp:
        tmp.write_text(table)
    print(table)
    return report
