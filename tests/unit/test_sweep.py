"""Sweep aggregation on fixture job directories, the tuned-agent writer, and per-job threads."""

import json
import math
import re
from types import SimpleNamespace

import pytest
import yaml
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.types import RunMode
from omegaconf import OmegaConf

from valve_torchrl.analysis import sweep as S
from valve_torchrl.analysis.statistics import median_ci
from valve_torchrl.config import CONF_DIR, validate_train
from valve_torchrl.reporting import sweep as W
from valve_torchrl.reporting.results import find_jobs
from valve_torchrl.train import job_threads
from valve_torchrl.training.tuning import render_tuned_agent


def make_job(root, num, overrides, *, iae=None, travel=None, ret=None, error=None):
    """A job directory as the train app leaves it: .hydra/, then training.json or error.txt."""
    d = root / f"{num}_job"
    (d / ".hydra").mkdir(parents=True)
    (d / ".hydra" / "overrides.yaml").write_text(yaml.safe_dump(overrides))
    (d / ".hydra" / "hydra.yaml").write_text(yaml.safe_dump({"hydra": {"job": {"num": num}}}))
    if iae is not None:
        doc = {"stages": [{"validation": {"iae": iae, "valve_travel": travel, "settling_time_s": 10.0,
                                          "overshoot_pct": 1.0}, "final_return": ret}],
               "objective": {"name": "validation_iae", "value": iae}, "final_return": ret, "stage_wall_s": 1.0}
        (d / "training.json").write_text(json.dumps(doc))
    elif error is not None:
        (d / "error.txt").write_text(error + "\n\nTraceback ...")
    return d


@pytest.fixture
def sweep_dir(tmp_path):
    # reward.scale = 1, 0.1 over seeds 0-2 (one seed of 0.1 unfinished), -1 failing, in job order;
    # the directory names sort differently from the job numbers (10 < 2 as text)
    vals = {(1, 0): (100.0, 50.0, 900.0), (1, 1): (300.0, 70.0, 800.0), (1, 2): (200.0, 60.0, 1000.0),
            (0.1, 0): (400.0, 20.0, 500.0), (0.1, 1): (600.0, 40.0, 700.0)}
    num = 0
    for scale in (1, 0.1):
        for seed in range(3):
            ov = [f"reward.scale={scale}", f"seed={seed}", "hydra.launcher.n_jobs=2", "threads=1"]
            if (scale, seed) in vals:
                iae, travel, ret = vals[scale, seed]
                make_job(tmp_path, num + 10 * (num == 2), ov, iae=iae, travel=travel, ret=ret)
            else:
                make_job(tmp_path, num + 10 * (num == 2), ov)
            num += 1
    make_job(tmp_path, 20, ["reward.scale=-1", "seed=0", "hydra.launcher.n_jobs=2", "threads=1"],
             error="ConfigError: reward.scale must be > 0, got -1.0")
    return tmp_path


def test_jobs_are_read_in_job_order_with_their_status(sweep_dir):
    jobs = find_jobs(sweep_dir)
    assert [j.num for j in jobs] == [0, 1, 3, 4, 5, 12, 20]
    assert [j.status for j in jobs] == ["ok"] * 4 + ["unfinished", "ok", "failed"]
    assert jobs[0].overrides == {"reward.scale": "1", "seed": "0", "threads": "1"}  # hydra.* dropped
    assert jobs[-1].error == "ConfigError: reward.scale must be > 0, got -1.0"
    assert S.swept_keys(jobs) == ["reward.scale"]  # seed and constant threads are not swept


def _agents_job(root, num, overrides, agents, *, axes=(), error=None):
    """A multirun job of ``train.agents=len(agents)`` as the train app leaves it: its own .hydra/,
    agents.json, and each started agent's directory with its separate run's .hydra/ (then
    training.json when it finished). ``agents``: per agent (seed, axis values, state), state one
    of "done", "started", "absent"."""
    d = make_job(root, num, overrides, error=error)
    listing = {"n_agents": len(agents), "axes": {k: [] for k in axes},
               "agents": [{"index": i, "dir": f"{i}_seed:{seed}", "seed": seed, **vals}
                          for i, (seed, vals, _) in enumerate(agents)]}
    (d / "agents.json").write_text(json.dumps(listing))
    base = [o for o in overrides if not o.startswith(("seed=", "train.agents=", "++train.axes="))]
    for i, (seed, vals, state) in enumerate(agents):
        if state == "absent":
            continue
        own = [*base, f"seed={seed}", *(f"{k}={v}" for k, v in vals.items())]
        agent = make_job(d, i, own, iae=100.0 + i if state == "done" else None, travel=5.0, ret=1.0)
        agent.rename(d / f"{i}_seed:{seed}")
    return d


def test_a_job_of_several_agents_counts_as_its_agents(tmp_path):
    """train.agents=3 jobs of a multirun: each agent is a job with its separate run's overrides,
    in job order, whatever its state (finished, started, not started, failed)."""
    make_job(tmp_path, 0, ["reward.scale=1", "seed=9"], iae=50.0, travel=1.0, ret=2.0)
    _agents_job(tmp_path, 1, ["reward.scale=1", "seed=0", "train.agents=3"],
                [(0, {}, "done"), (1, {}, "started"), (2, {}, "absent")])
    _agents_job(tmp_path, 2, ["seed=4", "train.agents=2", "++train.axes={reward.scale:[0.1,10]}"],
                [(4, {"reward.scale": 0.1}, "done"), (5, {"reward.scale": 10}, "absent")], axes=("reward.scale",))
    _agents_job(tmp_path, 3, ["reward.scale=2", "seed=0", "train.agents=2"],
                [(0, {}, "started"), (1, {}, "absent")], error="RuntimeError: boom")
    jobs = find_jobs(tmp_path)
    assert [(j.num, j.status) for j in jobs] == [
        (0, "ok"), (1, "ok"), (1, "unfinished"), (1, "unfinished"), (2, "ok"), (2, "unfinished"),
        (3, "failed"), (3, "failed")]
    assert [j.overrides for j in jobs[1:6]] == [
        {"reward.scale": "1", "seed": "0"}, {"reward.scale": "1", "seed": "1"},
        {"reward.scale": "1", "seed": "2"},  # not started: the listing's seed
        {"reward.scale": "0.1", "seed": "4"}, {"reward.scale": "10", "seed": "5"}]  # the axis value
    assert jobs[1].metrics["validation_iae"] == 100.0 and jobs[-1].error == "RuntimeError: boom"
    # The summary groups the agents by arm as it groups single jobs: reward.scale=1 over seeds 9, 0
    rows = {r["value"]: r for r in S.summarize(jobs)["rows"]}
    assert rows["reward.scale=1"]["seeds"] == ["9", "0"] and rows["reward.scale=1"]["unfinished"]
    assert rows["reward.scale=1"]["validation_iae"]["median"] == 75.0  # (50 + 100) / 2
    assert rows["reward.scale=0.1"]["validation_iae"]["median"] == 100.0
    assert rows["reward.scale=2"]["validation_iae"]["n"] == 0 and len(rows["reward.scale=2"]["failed"]) == 2


def test_summary_table_medians_and_failures(sweep_dir):
    summary = S.summarize(find_jobs(sweep_dir))
    rows = summary["rows"]
    assert [r["value"] for r in rows] == ["reward.scale=1", "reward.scale=0.1", "reward.scale=-1"]
    assert summary["n_jobs"] == 7 and summary["n_failed"] == 1
    # hand-computed medians of the fixture values
    assert rows[0]["validation_iae"]["median"] == 200.0 and rows[0]["valve_travel"]["median"] == 60.0
    assert rows[0]["final_return"]["median"] == 900.0 and rows[0]["seeds"] == ["0", "1", "2"]
    assert rows[1]["validation_iae"]["median"] == 500.0 and rows[1]["unfinished"] and rows[1]["seeds"] == ["0", "1"]
    assert rows[2]["validation_iae"]["n"] == 0 and rows[2]["validation_iae"]["median"] is None
    assert rows[2]["failed"][0]["error"].startswith("ConfigError: reward.scale must be > 0")
    md = W.render_markdown(summary)
    assert "| reward.scale=1 | 3 | 200 [" in md and "| reward.scale=-1 | 0 (+1 failed/unfinished) | n/a" in md
    assert "reward.scale must be > 0, got -1.0" in md


@pytest.mark.parametrize(("text", "span"), [
    ("TypeError: __init__() takes 2", "`TypeError: __init__() takes 2`"),  # rendered as bold "init" before
    ("a `b` c", "``a `b` c``"), ("`x`", "`` `x` ``"), ("two\nlines", "`two lines`")])
def test_code_spans_keep_the_text_literal(text, span):
    from markdown_it import MarkdownIt

    from valve_torchrl.reporting.tables import code

    assert code(text) == span
    html = MarkdownIt().render(code(text))  # CommonMark: the span's content comes back verbatim
    assert html == "<p><code>" + text.replace("\n", " ").replace("<", "&lt;") + "</code></p>\n"


def test_median_ci_bounds():
    ci = median_ci([1.0, 2.0, 3.0, 4.0, 100.0])
    assert ci["median"] == 3.0 and 1.0 <= ci["ci_low"] <= 3.0 <= ci["ci_high"] <= 100.0
    one = median_ci([5.0, math.nan])  # NaN skipped: one value, no interval
    assert one["n"] == 1 and one["median"] == 5.0 and one["ci_low"] is None
    same = median_ci([2.0, 2.0, 2.0])
    assert same["ci_low"] == same["ci_high"] == 2.0


def test_write_sweep_files(sweep_dir, tmp_path):
    paths = W.run_sweep_aggregation(sweep_dir)
    assert {p.name for p in paths.values()} == {"sweep.json", "sweep.md", "sweep.png"}
    assert all(p.is_file() and p.parent == sweep_dir / "aggregate" for p in paths.values())
    assert json.loads(paths["json"].read_text())["rows"][0]["validation_iae"]["values"] == [100.0, 300.0, 200.0]


def test_a_diverged_job_is_aggregated_as_nan_not_a_crash(tmp_path):
    """training.json stores a diverged NaN as null (io.atomic_write_json); float(None) stopped the aggregate."""
    make_job(tmp_path, 0, ["seed=0"], iae=100.0, travel=50.0, ret=900.0)
    d = make_job(tmp_path, 1, ["seed=1"], iae=200.0, travel=60.0, ret=800.0)
    doc = json.loads((d / "training.json").read_text())
    doc["objective"]["value"] = doc["stages"][0]["validation"]["iae"] = None
    doc["stages"][0]["validation"]["valve_travel"] = doc["final_return"] = None
    (d / "training.json").write_text(json.dumps(doc))
    assert all(math.isnan(v) for v in S.job_metrics(doc).values())
    paths = W.run_sweep_aggregation(tmp_path)
    row = json.loads(paths["json"].read_text())["rows"][0]
    assert row["validation_iae"]["median"] == 100.0  # the finite job's value
    # ... and the table says the median is over 1 of the 2 seeds (it read as if over both)
    md = paths["md"].read_text()
    assert "| 2 | 100 (1/2) | 50 (1/2) | 900 (1/2) |" in md


def test_an_unreadable_training_json_is_a_failed_job_naming_the_file(tmp_path):
    """A truncated record ended the sweep aggregate in a bare JSONDecodeError naming no file."""
    make_job(tmp_path, 0, ["seed=0"], iae=100.0, travel=50.0, ret=900.0)
    d = make_job(tmp_path, 1, ["seed=1"], iae=200.0, travel=60.0, ret=800.0)
    (d / "training.json").write_text((d / "training.json").read_text()[:30])
    paths = W.run_sweep_aggregation(tmp_path)
    summary = json.loads(paths["json"].read_text())
    assert summary["n_failed"] == 1
    (failed,) = summary["rows"][0]["failed"]
    assert failed["seed"] == "1" and failed["error"] == f"{d / 'training.json'}: present but unreadable (truncated or malformed JSON)"
    assert summary["rows"][0]["validation_iae"]["median"] == 100.0


def test_a_truncated_trace_is_an_error_naming_the_file(tmp_path):
    from valve_torchrl.reporting.results import read_trace

    path = tmp_path / "trace.csv"
    path.write_text("controller,t,r,y,u,x\nddpg,0,1,2,3,4\nddpg,0.1,1,2\n")
    with pytest.raises(ValueError, match=re.escape(f"{path}: present but unreadable") + r"[\s\S]*Line #3"):
        read_trace(path)


def test_not_a_sweep_dir_is_refused(tmp_path):
    with pytest.raises(FileNotFoundError, match="holds no job directories"):
        W.run_sweep_aggregation(tmp_path)


def test_tuned_agent_text():
    text = render_tuned_agent({"agent.lr_actor": 3e-4, "agent.batch_size": 128}, 1234.5, "ddpg_paper", "runs/x")
    doc = yaml.safe_load(text)
    assert doc == {"defaults": ["ddpg_paper", "_self_"], "name": "tuned", "lr_actor": 3e-4, "batch_size": 128}
    assert "validation IAE 1234.5" in text
    with pytest.raises(ValueError, match="exploration.sigma_pct"):
        render_tuned_agent({"agent.tau": 1e-3, "exploration.sigma_pct": 2.0}, 1.0, "ddpg_paper", "x")
    with pytest.raises(ValueError, match="no agent"):
        render_tuned_agent({}, 1.0, "ddpg_paper", "x")


def test_a_tuned_nested_key_is_written_nested_and_composes(tmp_path):
    """agent.caps.lambda_t used to be written as the flat key caps.lambda_t, which agent=tuned refused."""
    import shutil

    from valve_torchrl.config import CONF_DIR

    text = render_tuned_agent({"agent.lr_actor": 3e-4, "agent.caps.lambda_t": 0.5, "agent.caps.lambda_s": 2.0},
                              1.0, "ddpg_paper", "runs/x")
    doc = yaml.safe_load(text)
    assert doc["lr_actor"] == 3e-4 and doc["caps"] == {"lambda_t": 0.5, "lambda_s": 2.0} and "caps.lambda_t" not in doc
    conf = tmp_path / "conf"
    shutil.copytree(CONF_DIR, conf)
    (conf / "agent" / "tuned.yaml").write_text(text)
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
            cfg = compose(config_name="train", overrides=["agent=tuned"])
    finally:
        GlobalHydra.instance().clear()
    assert (cfg.agent.caps.lambda_t, cfg.agent.caps.lambda_s, cfg.agent.lr_actor) == (0.5, 2.0, 3e-4)


def test_job_threads(monkeypatch):
    monkeypatch.setattr("os.cpu_count", lambda: 8)

    def hc(mode, launcher):
        return SimpleNamespace(mode=mode, launcher=OmegaConf.create(launcher))

    assert job_threads(hc(RunMode.RUN, {"n_jobs": 2})) is None  # a single run: all cores
    assert job_threads(hc(RunMode.MULTIRUN, {"n_jobs": 2})) == 4
    assert job_threads(hc(RunMode.MULTIRUN, {"n_jobs": -1})) == 1
    assert job_threads(hc(RunMode.MULTIRUN, {"n_jobs": 16})) == 1
    assert job_threads(hc(RunMode.MULTIRUN, {"cpus_per_task": 3})) == 3
    assert job_threads(hc(RunMode.MULTIRUN, {"cpus_per_task": None})) == 1
    assert job_threads(hc(RunMode.MULTIRUN, {"ray": {"remote": {"num_cpus": 2}}})) == 2


@pytest.mark.parametrize("name", sorted(p.stem for p in (CONF_DIR / "sweep").glob("*.yaml")))
def test_every_sweep_composes_at_each_of_its_values(compose_cfg, name):
    """Each value of each sweep of conf/sweep/ composes into a valid train config, and lands."""
    cfg = compose_cfg("train", [f"sweep={name}"])
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        params = compose("train", overrides=[f"sweep={name}"], return_hydra_config=True).hydra.sweeper.params
    assert params, name
    parser = OverridesParser.create()
    counts = []
    for key, spec in params.items():
        (ov,) = parser.parse_overrides([f"{key}={spec}"])
        values = list(ov.sweep_iterator()) if ov.is_sweep_override() else [ov.value()]
        counts.append(len(values))
        for value in values:
            point = compose_cfg("train", [f"sweep={name}", ov.get_key_element() + "=" + _text(value)])
            validate_train(OmegaConf.to_object(point))
            if OmegaConf.is_dict(OmegaConf.select(point, key)):  # a group: the option's own name
                assert point[key].name == value
            else:
                assert OmegaConf.to_container(OmegaConf.create({"v": OmegaConf.select(point, key)}))["v"] == value
    # A sweep varies something; a one-value parameter names its arm in the job folders (reading_author).
    assert max(counts) >= 2, (name, dict(zip(params, counts, strict=True)))
    if cfg.curriculum.name == "single" and "curriculum" not in params and name != "arms":  # the grade-I studies
        assert cfg.grade.name == "I_1"


def _text(value):
    return "[" + ",".join(map(str, value)) + "]" if isinstance(value, list) else str(value)


@pytest.mark.parametrize("dirname", ["grade:I_1+reward.scale:-1+seed:0", "agent.actor.hidden:[64,64]+seed:2",
                                     "exploration.decay:3e-05+seed:1", "reward:hybrid_x0p01+seed:0"])
def test_job_directories_work_unquoted_in_an_override(dirname):
    """What the train app names a job directory parses back as a plain path value (Hydra's grammar)."""
    from valve_torchrl.config import _path_safe

    path = f"/runs/multirun/x/3_{_path_safe(dirname)}/policy.pt"
    (ov,) = OverridesParser.create().parse_overrides([f"policy={path}"])
    assert ov.value() == path
    assert "[" not in path and "=" not in path
