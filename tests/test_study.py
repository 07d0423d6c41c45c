"""The multi-seed study's statistics: paired differences, intervals over seeds, verdicts, and the report."""

import json
import math
import sys
from pathlib import Path

import clis
import numpy as np
import pytest

from vista_exp import campaign
from vista_exp.errors import VistaError
from vista_exp.report.study import (
    Claim,
    Interval,
    claims,
    over_seeds,
    paired_difference,
    questions,
    verdict,
)
from vista_exp.report.tables import collect, gamma_table

BIN = Path(sys.executable).parent
TASKS = ("button-press-topdown-v3", "window-open-v3")


def write_run(
    folder: Path,
    method: str,
    seed: int,
    rhc: int,
    wins,
    blind_wins=None,
    gamma=0.1,
    loss="cosine",
    tracker="lk",
    lora="all_linear",
    vc=(2.0, 1.0),
    stages=(),
):
    """A vista-run job's results.json: wins[task] = the episode indices (of 10 per task) that succeed."""
    folder.mkdir(parents=True)
    episodes = []
    for variant, won in (("policy", wins), ("blind", blind_wins)):
        if won is None:
            continue
        for t in TASKS:
            for i in range(10):
                ok = i in won[t]
                episodes.append(
                    {
                        "task": t,
                        "seed": 10**9 + i,
                        "success": ok,
                        "steps": 10,
                        "blind": variant == "blind",
                        "vc": None if variant == "blind" else [[vc[0] if ok else vc[1]] * 32] * 2,
                    }
                )
    variants = {}
    for name, blind in (("policy", False), ("blind (blank image)", True)):
        mine = [e for e in episodes if e["blind"] == blind]
        if not mine:
            continue
        per_task = {t: {"successes": sum(e["success"] for e in mine if e["task"] == t), "episodes": 10} for t in TASKS}
        k = sum(v["successes"] for v in per_task.values())
        variants[name] = {"success_rate": k / 20, "ci95": [0, 1], "per_task": per_task}
    result = {
        **{k: variants["policy"][k] for k in ("success_rate", "ci95", "per_task")},
        "suite": "metaworld_mt10",
        "rhc": f"8-{rhc}",
        "horizon": 8,
        "variants": variants,
        "episodes": episodes,
        "pipeline": {
            "stages": list(stages),
            "settings": {
                "experiment": method,
                "gamma": gamma if method in ("vista", "dpo_then_sft") else None,
                "distill_loss": loss if method in ("vista", "dpo_then_sft") else None,
                "head": "discrete",
                "execute_horizon": rhc,
                "seed": seed,
                "tracker": tracker if method != "openvla_8step" else None,
                "stage1_lora": lora if method in ("vista", "dpo_then_sft") else None,
            },
        },
    }
    (folder / "results.json").write_text(json.dumps(result))


def all_tasks(indices):
    return {t: set(indices) for t in TASKS}


def test_paired_difference_matches_episodes_by_seed_task_and_episode_seed(tmp_path):
    # seed s: the baseline wins episodes 0..4 of each task, VISTA the same plus episode 5 + s (s = 0, 1, 2)
    for s in range(3):
        write_run(tmp_path / f"b{s}", "openvla_8step", s, 4, all_tasks(range(5)))
        write_run(tmp_path / f"v{s}", "vista", s, 4, all_tasks(list(range(5)) + [5 + s]))
    results = collect(tmp_path)
    d = paired_difference(results, "vista", "openvla_8step", "8-4")
    assert d.seeds == 3 and d.n == 60 and d.per_seed == pytest.approx((10.0, 10.0, 10.0))
    assert d.mean == pytest.approx(10.0)
    assert 0 < d.lo <= 10.0 <= d.hi < 25  # every pair differs by 0 or +1: the interval stays positive
    again = paired_difference(results, "vista", "openvla_8step", "8-4")
    assert (again.lo, again.hi) == (d.lo, d.hi)  # seeded
    assert paired_difference(results, "vista", "openvla_8step", "8-8") is None  # nothing played at 8-8


def test_paired_bootstrap_carries_the_spread_between_seeds(tmp_path):
    # the same +10 points on average, but +30 / -10 / +10 over the seeds: the seed level widens the interval
    spread = {0: list(range(8)), 1: list(range(4)), 2: list(range(6))}
    for s in range(3):
        write_run(tmp_path / "even" / f"b{s}", "openvla_8step", s, 4, all_tasks(range(5)))
        write_run(tmp_path / "even" / f"v{s}", "vista", s, 4, all_tasks(range(6)))
        write_run(tmp_path / "spread" / f"b{s}", "openvla_8step", s, 4, all_tasks(range(5)))
        write_run(tmp_path / "spread" / f"v{s}", "vista", s, 4, all_tasks(spread[s]))
    even = paired_difference(collect(tmp_path / "even"), "vista", "openvla_8step", "8-4")
    wide = paired_difference(collect(tmp_path / "spread"), "vista", "openvla_8step", "8-4")
    assert even.mean == pytest.approx(10.0) and wide.mean == pytest.approx(10.0)
    assert wide.per_seed == pytest.approx((30.0, -10.0, 10.0))
    assert wide.hi - wide.lo > even.hi - even.lo and wide.lo < 0 < even.lo


def test_over_seeds_is_students_t_and_one_seed_has_no_interval():
    iv = over_seeds({0: 1.0, 1: 2.0, 2: 3.0})
    assert iv.mean == pytest.approx(2.0)
    assert iv.hi - iv.mean == pytest.approx(4.302653 * 1.0 / math.sqrt(3), rel=1e-5)
    one = over_seeds({0: 0.5})
    assert one.seeds == 1 and math.isnan(one.lo) and "one seed" in one.text()


@pytest.mark.parametrize(
    "lo, hi, effect, expected",
    [
        (0.5, 9.0, 3.1, "reproduced"),
        (-9.0, -0.5, 3.1, "not reproduced (the opposite)"),
        (-9.0, 2.0, 3.1, "not reproduced (rules out the paper's +3.1)"),
        (-9.0, 5.0, 3.1, "inconclusive"),
        (-9.0, 2.0, None, "inconclusive"),
    ],
)
def test_verdict_rules(lo, hi, effect, expected):
    claim = Claim("c", "p", effect, Interval((lo + hi) / 2, lo, hi, 3, 60, ()))
    assert verdict(claim) == expected
    assert verdict(Claim("c", "p", None, None)) == "not measured"
    one_seed = verdict(Claim("c", "p", effect, Interval((lo + hi) / 2, lo, hi, 1, 40, ((lo + hi) / 2,))))
    assert one_seed == expected + (" at one seed (episode noise only)" if expected != "inconclusive" else "")


def test_the_gamma_table_compares_gamma_alone_on_the_seeds_every_gamma_has(tmp_path):
    for s, won in ((0, range(2)), (1, range(8)), (2, range(8))):  # gamma 0.1 over three seeds: 20%, 80%, 80%
        write_run(tmp_path / f"v{s}", "vista", s, 4, all_tasks(won))
    write_run(tmp_path / "g", "vista", 0, 4, all_tasks(range(5)), gamma=0.01)  # the one-seed ablation: 50%
    write_run(tmp_path / "l2", "vista", 0, 4, all_tasks(range(9)), loss="l2")  # gamma 0.1 too, but another loss
    table = gamma_table(collect(tmp_path))
    # gamma 0.1 at seed 0 only (20%, not 60% over three seeds), and the L2 run (one gamma) has no row of its own
    assert table.splitlines()[2:] == ["| metaworld_mt10 8-4, cosine | 50.0 | 20.0 |"]


def test_claims_name_the_one_seed_ablations_and_the_blind_baseline(tmp_path):
    for s in range(3):
        for rhc in (4, 8):
            write_run(tmp_path / f"b{s}{rhc}", "openvla_8step", s, rhc, all_tasks(range(5)), blind_wins=all_tasks([0]))
            write_run(tmp_path / f"v{s}{rhc}", "vista", s, rhc, all_tasks(range(6)))
            write_run(tmp_path / f"d{s}{rhc}", "dpo_then_sft", s, rhc, all_tasks(range(4)), gamma=0.0)
    write_run(tmp_path / "g", "vista", 0, 4, all_tasks(range(3)), gamma=0.01)
    write_run(tmp_path / "l2", "vista", 0, 4, all_tasks(range(7)), loss="l2")
    write_run(tmp_path / "lm", "vista", 0, 4, all_tasks(range(5)), lora="lm_only")
    write_run(tmp_path / "or", "vista", 0, 4, all_tasks(range(8)), tracker="sim_oracle")
    results = collect(tmp_path)
    methods = {r.method for r in results}
    assert {"vista", "vista (gamma=0.01)", "vista (l2)", "vista (stage1 lm_only)", "vista (sim_oracle)", "openvla_8step (blind)"} <= methods
    found = {c.text: c for c in claims(results)}
    assert found["gamma 0.1 beats gamma 0.01, RHC 8-4"].measured.mean == pytest.approx(30.0)
    assert found["cosine distillation beats L2, RHC 8-4"].measured.mean == pytest.approx(-10.0)
    assert found["vista beats dpo_then_sft in success, RHC 8-8"].measured.mean == pytest.approx(20.0)
    assert found["VC: successful rollouts above failed ones (vista)"].measured.mean == pytest.approx(1.0)
    asked = dict(questions(results))
    assert asked["OpenVLA-8step minus its blind baseline, RHC 8-4"].mean == pytest.approx(40.0)
    assert asked["exact (sim_oracle) tracks minus LK tracks, RHC 8-4"].mean == pytest.approx(20.0)
    assert asked["Stage 1 LoRA on all linear layers minus on the LM only, RHC 8-4"].mean == pytest.approx(10.0)


def test_report_prints_the_study_tables_and_the_forest_plot(tmp_path):
    runs = tmp_path / "runs"
    for s in range(3):
        write_run(runs / f"b{s}", "openvla_8step", s, 4, all_tasks(range(5)), blind_wins=all_tasks([]))
        write_run(runs / f"v{s}", "vista", s, 4, all_tasks(range(6)))
    proc = clis.run([str(BIN / "vista-report"), str(runs)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    md = (runs / "report.md").read_text()
    assert "## Success per training seed" in md and "| vista | 8-4 | 60 | 60 | 60 | 60.0 (36/60) |" in md
    assert "| VISTA beats OpenVLA-8step, RHC 8-4 |" in md and "| reproduced |" in md
    assert "openvla_8step (blind)" in md and (runs / "forest_plot.png").stat().st_size > 1000
    tex = (runs / "report.tex").read_text()  # the study's tables reach the LaTeX report too, escaped
    assert "% The paper's claims" in tex and r"VISTA beats OpenVLA-8step, RHC 8-4 & +3.1 (LIBERO mean 76.3 -> 79.4" in tex
    assert r"openvla\_8step & 8-4 & 50 & 50 & 50 & 50.0 (30/60) \\" in tex


def experiment_script(folder: str, name: str):
    """experiments/<folder>/<name>.py as a module (the drivers are scripts, not part of the package)."""
    import importlib

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "experiments" / folder))
    try:
        return importlib.import_module(name)
    finally:
        sys.path.pop(0)


@pytest.fixture(scope="module")
def run_study():
    return experiment_script("metaworld_study", "run_study")


def run_demo():
    return experiment_script("metaworld_demo", "run_demo")


def test_study_driver_lists_its_phases_and_refuses_an_unknown_one(run_study, tmp_path, capsys):
    assert run_study.main(["--out", str(tmp_path), "--list"]) == 0
    listed = capsys.readouterr().out
    assert "seed=0,1,2" in listed and "eval.blind_baseline=true" in listed and "tracker=sim_oracle" in listed
    assert run_study.main(["--out", str(tmp_path), "--only", "nope"]) == 2
    assert "unknown phase" in capsys.readouterr().err and not any(tmp_path.iterdir())


def test_each_starting_point_is_the_same_study_with_its_own_folder_and_readme_tables(run_study, tmp_path, capsys):
    snapshot = tmp_path / "prior"
    snapshot.mkdir()
    assert run_study.main(["--prior", str(snapshot), "--list"]) == 2  # no config.json: not a snapshot
    assert "make pretrain" in capsys.readouterr().err
    (snapshot / "config.json").write_text("{}")
    scratch = dict(run_study.phases(tmp_path))
    for prior, model, start in (
        (str(snapshot), None, ["model=prismatic_cpu", f"model.path={snapshot}"]),
        (None, "prismatic_cpu", ["model=prismatic_cpu"]),
    ):
        study = run_study.campaign(prior, model)
        phases = dict(study.phases(tmp_path))
        assert list(phases) == list(scratch) and phases["demonstrations"] == scratch["demonstrations"]
        for name in list(scratch)[1:-1]:  # every sweep: the start's overrides, and nothing else changed
            assert [a for a in phases[name] if a not in start] == scratch[name] and all(a in phases[name] for a in start)
        readme = study.readmes[0].read_text()
        for marker in [*study.markers, study.time_marker]:
            assert readme.count(f"<!-- {marker}:start -->") == 1 and marker not in run_study.STUDY.markers
        assert study.default_out != run_study.STUDY.default_out and study.results != run_study.STUDY.results
    assert run_study.campaign(None, None) is run_study.STUDY


def test_phase_times_add_up_and_keep_an_entry_written_beside_the_running_driver(tmp_path):
    log = tmp_path / "phases.json"
    campaign.record_phase(log, "methods", 100.0, finished=False)
    campaign.record_phase(log, "report", 2.0, finished=True)  # e.g. `--only report` while methods runs
    campaign.record_phase(log, "methods", 50.5, finished=True)
    times = json.loads(log.read_text())
    assert times["methods"] == {"seconds": 150.5, "invocations": 2, "finished": True}
    assert times["report"] == {"seconds": 2.0, "invocations": 1, "finished": True}


def test_time_split_adds_the_parts_the_artifacts_recorded_and_lists_the_phases(tmp_path):
    stage = tmp_path / "artifacts" / "stage0-sft-abc"
    stage.mkdir(parents=True)
    (stage / "train_summary.json").write_text(json.dumps({"train_seconds": 600.0}))
    evaluation = tmp_path / "artifacts" / "eval-def"
    evaluation.mkdir()
    (evaluation / "results.json").write_text(json.dumps({"wall_seconds": 120.0}))
    for job in ("0", "1"):  # two jobs share the stage and the evaluation: reuse saved half the work
        (tmp_path / "runs" / "p" / job).mkdir(parents=True)
        (tmp_path / "runs" / "p" / job / "results.json").write_text(
            json.dumps({"pipeline": {"stages": [{"artifact": str(stage)}]}, "evaluation": str(evaluation)})
        )
    campaign.record_phase(tmp_path / "phases.json", "demonstrations", 60.0, finished=True)
    campaign.record_phase(tmp_path / "phases.json", "p", 840.0, finished=False)
    text = campaign.time_split(tmp_path)
    assert "| Stage 0 (SFT) | 1 | 10.0 |" in text and "| evaluation | 1 | 2.0 |" in text
    assert "| **total** | | **15.0** |" in text and "| p | 1 | 14.0 | no |" in text and "saved 50%" in text


def test_rollout_vc_is_the_mean_over_queries_and_tokens():
    from vista_exp.report.study import rollout_vc

    assert rollout_vc({"vc": [[1.0, 3.0], [2.0, 2.0]]}) == pytest.approx(2.0)
    assert rollout_vc({"vc": None}) is None and np.isfinite(rollout_vc({"vc": [[0.0]]}))


def test_publish_copies_the_report_and_splices_its_tables_into_the_readme(run_study, tmp_path):
    runs = tmp_path / "out" / "runs"
    for s in range(2):
        write_run(runs / f"b{s}", "openvla_8step", s, 4, all_tasks(range(5)), blind_wins=all_tasks([]))
        write_run(runs / f"v{s}", "vista", s, 4, all_tasks(range(6)))
    assert clis.run([str(BIN / "vista-report"), str(runs)], capture_output=True).returncode == 0
    (tmp_path / "out" / "time.md").write_text("| part | runs | minutes |\n")
    readme, main_readme = tmp_path / "README.md", tmp_path / "MAIN.md"
    readme.write_text("# Study\n\n<!-- verdicts:start -->\nold\n<!-- verdicts:end -->\n\nkept\n<!-- time:start -->\n<!-- time:end -->\n")
    main_readme.write_text("# Main\n<!-- verdicts:start -->\n<!-- verdicts:end -->\n")
    markers = run_study.STUDY.markers
    campaign.publish(tmp_path / "out", tmp_path / "results", (readme, main_readme), markers)
    assert "| VISTA beats OpenVLA-8step, RHC 8-4 |" in main_readme.read_text()
    assert "| part | runs | minutes |" not in main_readme.read_text()  # it has no time markers
    text = readme.read_text()
    assert "old" not in text and "| VISTA beats OpenVLA-8step, RHC 8-4 |" in text and "kept" in text
    assert "| part | runs | minutes |" in text and text.count("<!-- verdicts:start -->") == 1
    assert (tmp_path / "results" / "report.md").exists() and (tmp_path / "results" / "forest_plot.png").exists()
    campaign.publish(tmp_path / "out", tmp_path / "results", (readme,), markers)
    assert readme.read_text() == text  # publishing again changes nothing
    demo_readme = tmp_path / "DEMO.md"  # the demo's marker takes the methods table, blind baseline included
    demo_readme.write_text("<!-- demo:start -->\n<!-- demo:end -->\n")
    campaign.publish(tmp_path / "out", tmp_path / "results", (demo_readme,), run_demo().campaign("quick", []).markers)
    table = demo_readme.read_text()
    assert "| method | RHC 8-4 |" in table and "| openvla_8step (blind) | 0.0 [0, " in table and "| vista |" in table
    assert "\n## " not in table  # the section's body, not the next heading
    both = tmp_path / "BOTH.md"  # two campaigns' time splits in one README: each between its own markers
    both.write_text("<!-- time:start -->\nscratch\n<!-- time:end -->\n<!-- time_prior:start -->\n<!-- time_prior:end -->\n")
    campaign.publish(tmp_path / "out", tmp_path / "results", (both,), {}, time_marker="time_prior")
    assert "scratch" in both.read_text() and both.read_text().count("| part | runs | minutes |") == 1


def test_the_demo_is_the_studys_seed_zero_with_the_blind_baseline_on_the_baseline_alone(run_study, tmp_path, capsys):
    demo_driver = run_demo()
    demo = dict(demo_driver.campaign("quick", []).phases(tmp_path))
    study = dict(run_study.campaign(str(demo_driver.PRIOR), None).phases(tmp_path))  # the study from the prior
    assert (demo_driver.PRIOR / "config.json").is_file()  # the shipped snapshot: a fresh clone runs the demo
    scratch = dict(demo_driver.campaign("scratch", []).phases(tmp_path))
    assert not any("model" in a for a in scratch["vista"]) and "model=prismatic_cpu" in demo["vista"]
    assert list(demo) == ["demonstrations", "openvla_8step", "vista", "report"]

    def training(argv):  # what decides the stages' hashes: everything but the evaluation's keys and the sweep folder
        return sorted(a for a in argv[2:] if not a.startswith(("eval.", "hydra.", "experiment=", "seed=")))

    assert training(demo["openvla_8step"]) == training(demo["vista"])  # one Stage 0 for both methods
    assert training(demo["vista"]) == training(study["methods"])  # the study's scale
    assert training(scratch["vista"]) == training(dict(run_study.phases(tmp_path))["methods"])  # and from scratch
    assert "eval.blind_baseline=true" in demo["openvla_8step"] and "eval.blind_baseline=true" not in demo["vista"]
    assert demo_driver.main(["--out", str(tmp_path), "--list", "--", "seed=3"]) == 0
    listed = capsys.readouterr().out
    assert listed.count("seed=3") == 2 and "vista-report" in listed
    assert demo_driver.main(["--design", "full", "--out", str(tmp_path), "--list"]) == 0
    assert "reach-v3,drawer-close-v3,button-press-topdown-v3,window-open-v3" in capsys.readouterr().out
    assert demo_driver.main(["--out", str(tmp_path), "--only", "nope"]) == 2 and not any(tmp_path.iterdir())
    for readme in demo_driver.campaign("quick", []).readmes:  # where make demo writes its table
        assert readme.read_text().count("<!-- demo:start -->") == 1


def write_study(root: Path, base_wins: int, vista_wins: int, stage0_vc: tuple[float, ...]) -> Path:
    """Three seeds of OpenVLA-8step (with its blind baseline and Stage 0's VC on the fixed frames, one value per
    seed) and VISTA, each winning the first `*_wins` of 10 episodes per task; the runs folder."""
    runs = root / "runs"
    for s, vc in enumerate(stage0_vc):
        artifact = root / "artifacts" / f"stage0-{s}"
        artifact.mkdir(parents=True)
        (artifact / "visual_conditioning.json").write_text(
            json.dumps({"curves": [{"step": 0, "vc": [vc, vc]}], "action_dim": 1, "view": "plain"})
        )
        stage = {"stage": "stage0", "name": "sft", "artifact": str(artifact)}
        write_run(runs / f"b{s}", "openvla_8step", s, 4, all_tasks(range(base_wins)), blind_wins=all_tasks([]), stages=[stage])
        write_run(runs / f"v{s}", "vista", s, 4, all_tasks(range(vista_wins)), stages=[stage])
    return runs


def test_a_summary_keeps_the_claims_and_episodes_of_its_runs(tmp_path):
    from vista_exp.report.compare import load_summary
    from vista_exp.report.study import outcomes

    runs = write_study(tmp_path, 5, 6, (0.5, 0.6, 0.7))
    assert clis.run([str(BIN / "vista-report"), str(runs)], capture_output=True).returncode == 0
    kept, fresh = load_summary(runs / "summary.json"), load_summary(runs)  # the file, and the runs folder itself
    assert kept == fresh
    results = collect(runs)
    assert kept.outcomes[("vista", "8-4")] == outcomes(results, "vista", "8-4") and len(kept.outcomes[("vista", "8-4")]) == 60
    assert kept.stage_vc["openvla_8step"]["stage0"] == pytest.approx({0: 0.5, 1: 0.6, 2: 0.7})
    claim = next(c for c in kept.claims if c["text"] == "VISTA beats OpenVLA-8step, RHC 8-4")
    assert claim["verdict"] == "reproduced" and claim["measured"]["mean"] == pytest.approx(10.0)
    (runs / "summary.json").write_text(json.dumps({"format": 0}))
    with pytest.raises(VistaError, match="not a study summary of format 1"):
        load_summary(runs)


def test_starting_points_are_compared_as_independent_studies(tmp_path):
    from scipy.stats import ttest_ind

    from vista_exp.report.compare import _success, difference, load_summary, premise_side_by_side

    scratch = load_summary(write_study(tmp_path / "scratch", 3, 4, (0.2, 0.3, 0.25)))
    prior = load_summary(write_study(tmp_path / "prior", 8, 8, (0.6, 0.8, 0.7)))
    d = difference(_success(prior, "openvla_8step", "8-4"), _success(scratch, "openvla_8step", "8-4"), "rate", np.random.default_rng(0))
    # 80% against 30% over 60 episodes each, resampled on each side: the normal approximation's half-width
    half = 1.96 * 100 * math.sqrt(0.8 * 0.2 / 60 + 0.3 * 0.7 / 60)
    assert d.mean == pytest.approx(50.0) and d.lo == pytest.approx(50 - half, abs=2) and d.hi == pytest.approx(50 + half, abs=2)
    table = premise_side_by_side([("from scratch", scratch), ("from the prior", prior)])
    cells = [[c.strip() for c in line.strip("|").split("|")] for line in table.splitlines()[2:]]
    rows = {c[0]: c[1:] for c in cells}
    assert rows["OpenVLA-8step success, RHC 8-4"][:2] == [
        "30.0% [18.3, 41.7]",
        "80.0% [70.0, 90.0]",
    ]  # the normal approximation: +-11.6, +-10.1
    assert rows["OpenVLA-8step minus its blind baseline, RHC 8-4"][2].endswith(": higher")
    assert rows["VISTA minus OpenVLA-8step, RHC 8-4"][2].startswith("-10.0 pts [")  # the margin shrinks from +10 to 0
    ci = ttest_ind([0.6, 0.8, 0.7], [0.2, 0.3, 0.25], equal_var=False).confidence_interval()
    vc = rows["VC on the fixed frames, Stage 0 (OpenVLA-8step)"]
    assert vc[:2] == ["0.250 [0.126, 0.374]", "0.700 [0.452, 0.948]"]
    assert vc[2] == f"+0.450 [{ci.low:+.3f}, {ci.high:+.3f}]: higher"  # Welch's t over the two studies' seeds
    assert "not run" not in table  # both studies ran every row that is there
    assert "VISTA minus DPO-then-SFT" not in table  # neither study ran DPO-then-SFT: the row is left out


def test_compare_cli_and_the_study_driver_publish_the_side_by_side_tables(run_study, tmp_path):
    here = tmp_path / "study"
    for folder, wins in (("results-prismatic_cpu", 3), ("results-prior", 8)):
        runs = write_study(tmp_path / folder, wins, wins, (0.2, 0.3, 0.4))
        assert clis.run([str(BIN / "vista-report"), str(runs), "--out", str(here / folder)], capture_output=True).returncode == 0
    marks = "".join(f"<!-- {m}:start -->\nold\n<!-- {m}:end -->\n" for m in run_study.SIDE_BY_SIDE)
    (here / "README.md").write_text("# Study\n" + marks)
    out = run_study.publish_comparison(here)
    md = out.read_text()
    assert "| claim | the paper | from scratch, prismatic_cpu | from the prior |" in md
    assert "| quantity | from scratch, prismatic_cpu | from the prior | from the prior minus from scratch, prismatic_cpu |" in md
    readme = (here / "README.md").read_text()
    assert "old" not in readme and "| VISTA beats OpenVLA-8step, RHC 8-4 |" in readme and "| OpenVLA-8step success, RHC 8-4 |" in readme
    (here / "results-prior" / "summary.json").unlink()
    assert run_study.publish_comparison(here) is None  # one starting point: nothing to put beside it
    report = str(BIN / "vista-report")
    for argv, message in (
        ([report, "--compare", "A=" + str(here / "results-prismatic_cpu")], "--out"),
        ([report, "--compare", "A=" + str(here / "results-prismatic_cpu"), "--out", str(tmp_path / "c")], "at least two studies"),
        ([report, "--compare", "nolabel", "B=x", "--out", str(tmp_path / "c")], "'nolabel' is not LABEL=PATH"),
        ([report, "--compare", "A=" + str(tmp_path / "nowhere"), "B=x", "--out", str(tmp_path / "c")], "no study at"),
    ):
        proc = clis.run(argv, capture_output=True, text=True)
        assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    assert not (tmp_path / "c").exists()  # a refused comparison writes nothing
