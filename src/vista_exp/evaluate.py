"""`vista-eval policy=<folder> eval=metaworld|libero`: success rates with Wilson 95% intervals."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from vista_exp.cli import hydra_command
from vista_exp.envs import env_class, resolve_tasks
from vista_exp.errors import VistaError
from vista_exp.eval.expert import ScriptedExpert, is_expert
from vista_exp.eval.protocol import EvalJob
from vista_exp.eval.results import markdown_table, summarize
from vista_exp.fileio import atomic_path, write_json
from vista_exp.planning import base_path, eval_device, parse_shard, render_size


def check_policy_matches(info: dict, action_dim: int, suite: str, env_action_dim: int, stats_dim: int) -> None:
    if action_dim != env_action_dim or stats_dim != env_action_dim:
        raise VistaError(
            f"the policy outputs {action_dim}-dimensional actions (statistics over {stats_dim}) but {suite} takes {env_action_dim}",
            f"evaluate a policy trained on {suite} data",
        )
    trained = info.get("suite")
    if trained and trained != suite:
        raise VistaError(
            f"the policy was trained on {trained} data; its normalization statistics do not fit {suite}",
            f"set eval.suite={trained}, or train on {suite} demonstrations",
        )


def policy_meta(cfg: DictConfig, simulator) -> dict:
    """What evaluation reads of the policy: its policy.json (with the normalizer), a released snapshot's same
    fields, or the scripted expert's (horizon 8, the simulator's actions, no training data)."""
    from vista_exp.models.policy import policy_info

    if is_expert(str(cfg.policy)):
        dim = simulator.action_dim
        return {"action_dim": dim, "horizon": ScriptedExpert.horizon, "normalizer": {"mask": [True] * dim}, "data": {}}
    return policy_info(Path(str(cfg.policy)), cfg.eval.get("unnorm_key"), cfg.eval.suite)


def plan(cfg: DictConfig) -> tuple[list[EvalJob], dict]:
    policy_dir = Path(str(cfg.policy))
    e = cfg.eval
    env = str(e.env)
    simulator = env_class(env)
    meta = policy_meta(cfg, simulator)
    info = meta.get("data", {})
    suite = e.suite or info.get("suite")
    if not suite:
        raise VistaError(
            "the policy was not trained on simulator data and eval.suite is not set", "set eval.suite=<suite> (e.g. metaworld_mt10)"
        )
    trained_tasks = info.get("tasks") if suite == info.get("suite") else None
    tasks = resolve_tasks(env, suite, e.tasks or trained_tasks)
    render = render_size(info, e.render_size)
    env_dim = simulator.action_dim
    stats_dim = len(meta["normalizer"]["mask"])
    check_policy_matches(info, int(meta["action_dim"]), suite, env_dim, stats_dim)
    if len(e.wait_action) != env_dim:
        raise VistaError(
            f"eval.wait_action has {len(e.wait_action)} entries but {suite} takes {env_dim}", f"set eval.wait_action to {env_dim} numbers"
        )
    gripper = e.gripper or ("openvla" if info.get("gripper") == "openvla" else "env")
    video_dir = str(Path(cfg.output_dir) / "videos") if e.video else None
    seeds = tuple(int(e.seed_base) + i for i in range(int(e.episodes_per_task)))
    protocol = {
        "policy_steps": int(e.max_steps or simulator.default_max_steps(suite)),
        "wait_steps": int(e.wait_steps),
        "wait_action": [float(x) for x in e.wait_action],
        "init_states": bool(e.init_states),
        "env_seed": None if e.get("env_seed") is None else int(e.env_seed),
        "render_size": render,
        # frames as the training store's were rendered (train.store_render: fast unless the store says otherwise)
        "fast_render": bool(info.get("fast_render", True)),
        "center_crop": bool(info.get("augment", False)),
        "image_pipeline": info.get("image_pipeline", "policy") if e.image_pipeline == "auto" else str(e.image_pipeline),
        "gripper": gripper,
    }
    jobs = [
        EvalJob(
            policy=str(policy_dir),
            env=env,
            suite=suite,
            task=t,
            seeds=seeds,
            init_states=protocol["init_states"],
            render_size=render,
            execute_horizon=int(e.execute_horizon),
            max_steps=protocol["policy_steps"],
            wait_steps=protocol["wait_steps"],
            wait_action=tuple(protocol["wait_action"]),
            gripper=gripper,
            blind=blind,
            video_dir=video_dir,
            record_vc=bool(e.get("record_vc", False)),
            fast_render=protocol["fast_render"],
            center_crop=protocol["center_crop"],
            image_pipeline=protocol["image_pipeline"],
            env_seed=protocol["env_seed"],
            unnorm_key=meta.get("unnorm_key"),
            video_failures=bool(e.get("video_failures", False)) and bool(e.video),
            base_path=base_path(cfg),
        )
        for blind in ([False, True] if e.blind_baseline else [False])
        for t in tasks
    ]
    jobs = take_shard(jobs, e.get("shard"), simulator.episodes_independent)
    return jobs, {
        "env": env,
        "suite": suite,
        "tasks": tasks,
        "render_size": render,
        "gripper": gripper,
        "horizon": meta["horizon"],
        "protocol": protocol,
    }


def take_shard(jobs: list[EvalJob], spec, independent: bool) -> list[EvalJob]:
    """Shard i of n of the planned episodes: every n-th episode (in the fixed order variant, task, seed) where
    episodes are independent, else every n-th task (a task's episodes depend on each other: they stay together).
    The n shards together are exactly the unsharded evaluation; vista-report merges them."""
    import dataclasses

    shard = parse_shard(spec)
    if shard is None:
        return jobs
    i, n = shard
    ordered = sorted(jobs, key=lambda j: (j.blind, j.task))
    if not independent:
        return [j for k, j in enumerate(ordered) if k % n == i]
    episodes = [(j, s) for j in ordered for s in j.seeds]
    mine = {(j.blind, j.task, s) for k, (j, s) in enumerate(episodes) if k % n == i}
    kept = [dataclasses.replace(j, seeds=tuple(s for s in j.seeds if (j.blind, j.task, s) in mine)) for j in ordered]
    return [j for j in kept if j.seeds]


def settings_key(jobs: list[EvalJob], setup: dict) -> str:
    """What decides the episodes (the policy, the protocol, the plan), not how fast they are run: episodes in
    an episodes file written under another key are not resumed."""
    import hashlib
    import json
    from dataclasses import asdict

    # where the base snapshot lies is not which one it is (load_policy checks its fingerprint)
    plan = [{k: v for k, v in asdict(j).items() if k not in ("video_dir", "video_failures", "base_path")} for j in jobs]
    return hashlib.sha256(json.dumps([plan, setup["protocol"]], sort_keys=True, default=str).encode()).hexdigest()[:16]


def evaluate_episodes(cfg: DictConfig, jobs: list[EvalJob], setup: dict, out: Path) -> list:
    """Every planned episode's result: those already in out/episodes.jsonl (same settings) and the rest, played
    now by eval.num_envs simulators and one batched policy in this process (eval/runner.py), and appended one
    line each as they finish."""
    from tqdm import tqdm

    from vista_exp.eval.episodes import EpisodesFile
    from vista_exp.eval.runner import VectorRunner
    from vista_exp.models.decoding import compile_for_evaluation

    e = cfg.eval
    log = EpisodesFile(out / "episodes.jsonl", settings_key(jobs, setup))
    done = log.resume(jobs, independent=env_class(setup["env"]).episodes_independent)
    remaining = sum(len(j.seeds) for j in jobs) - len(done)
    if done:
        print(f"evaluation: resumed after {len(done)} finished episode(s) in {out / 'episodes.jsonl'}, {remaining} to play")
    if not remaining:
        return log.results(jobs)
    policy = load_eval_policy(jobs[0], str(e.device))
    chunks = sum(len(j.seeds) * -(-j.max_steps // j.execute_horizon) for j in jobs)
    slots = max(1, min(int(e.get("batch_size") or e.num_envs or 1), sum(len(j.seeds) for j in jobs)))
    compile_for_evaluation(policy, e.compile, chunks, slots, any(j.record_vc for j in jobs))
    bar = tqdm(total=remaining, desc="evaluation", unit="ep")
    wins = [0, 0]

    def progress(result) -> None:
        wins[0] += result.success
        wins[1] += 1
        # refresh=False: the update below redraws once, with the count and the rate that match it
        bar.set_postfix(success=f"{wins[0]}/{wins[1]} ({100 * wins[0] / wins[1]:.0f}%)", refresh=False)
        bar.update(1)

    try:
        VectorRunner(policy, jobs, int(e.num_envs), e.get("batch_size")).run(log.append, done, progress)
    finally:
        bar.close()
    return log.results(jobs)


def load_eval_policy(job: EvalJob, device: str):
    """The policy a job names: the scripted expert, or a policy folder or released snapshot on eval.device."""
    if is_expert(job.policy):
        return ScriptedExpert()
    from vista_exp.models import load_policy

    return load_policy(job.policy, device=eval_device(device), unnorm_key=job.unnorm_key, base_path=job.base_path)


def jobs_unsharded(cfg: DictConfig) -> list[EvalJob]:
    """The whole plan, whatever eval.shard says: its settings key names what shards of one evaluation share."""
    whole = OmegaConf.merge(cfg, {"eval": {"shard": None}})
    return plan(whole)[0]


def run(cfg: DictConfig) -> dict:
    if cfg.eval.get("protocol") == "chains":  # long-horizon chains (eval=libero_chains, eval=calvin)
        from vista_exp.eval.chain_eval import run_chain_eval

        return run_chain_eval(cfg)
    import time

    jobs, setup = plan(cfg)
    out = Path(cfg.output_dir)
    start = time.monotonic()
    results = evaluate_episodes(cfg, jobs, setup, out)
    wall = time.monotonic() - start
    summaries = {"policy": summarize([r for r in results if not r.blind])}
    if cfg.eval.blind_baseline:
        summaries["blind (blank image)"] = summarize([r for r in results if r.blind])
    main = summaries["policy"]
    e = cfg.eval
    report = {
        "success_rate": main["success_rate"],
        "ci95": main["ci95"],
        "per_task": main["per_task"],
        "suite": setup["suite"],
        "execute_horizon": int(e.execute_horizon),
        "horizon": setup["horizon"],
        "rhc": f"{setup['horizon']}-{int(e.execute_horizon)}",
        "episodes_per_task": int(e.episodes_per_task),
        "protocol": setup["protocol"],
        "policy": str(cfg.policy),
        "shard": e.get("shard"),
        "evaluation_key": settings_key(jobs_unsharded(cfg), setup),
        "policy_seconds": main["policy_seconds"],
        "sim_seconds": main["sim_seconds"],
        # this invocation's wall time (a resumed evaluation's earlier episodes ran in another)
        "wall_seconds": round(wall, 1),
        "variants": {k: {kk: v[kk] for kk in ("success_rate", "ci95", "per_task")} for k, v in summaries.items()},
        # every episode, the blind baseline's too (flagged): paired comparisons match them by task and seed
        "episodes": [d for v in summaries.values() for d in v["episodes_detail"]],
    }
    write_json(out / "results.json", report)
    table = (
        f"## {setup['suite']}, RHC {report['rhc']}, {e.episodes_per_task} episodes per task\n\n"
        f"success rate [Wilson 95% interval] (successes/episodes)\n\n{markdown_table(summaries)}\n\n"
        f"wall time: simulator {main['sim_seconds']:.0f} s, policy {main['policy_seconds']:.0f} s (summed over episodes)\n"
    )
    with atomic_path(out / "results.md") as tmp:
        tmp.write_text(table)
    print(table)
    return report


main = hydra_command("eval", run, "eval")


if __name__ == "__main__":
    main()
