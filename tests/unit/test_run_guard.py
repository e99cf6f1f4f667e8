"""valve_torchrl.apps in process: the guard agrees with the apps', errors, evaluate's resume."""

from __future__ import annotations

import json
import os
import time

import pytest
from hydra.core.utils import JobReturn, JobStatus
from hydra.types import RunMode
from omegaconf import OmegaConf

from valve_torchrl.apps import (
    AppError,
    RunGuard,
    config_differences,
    results_on_disk,
    run_evaluation_job,
)
from valve_torchrl.config import ConfigError
from valve_torchrl.evaluation import run_evaluation
from valve_torchrl.io import RunDirError
from valve_torchrl.stability_run import run_stability
from valve_torchrl.training.curriculum import run_training

SHORT = ["sim.duration=20", "figures=false"]


def _files(root):
    return {p: (p.read_bytes(), p.stat().st_mtime) for p in root.rglob("*") if p.is_file()}


@pytest.mark.parametrize(("app", "overrides", "planted", "found", "run"), [
    ("train", ["train.progress=false"], "stages/01_I_1/metrics.csv", "stages", run_training),
    ("evaluate", ["experiment=expt1_doe", *SHORT], "L_high_friction_low/trace.csv", "L_high_friction_low/trace.csv",
     run_evaluation),
    ("stability", ["controller=pid"], "stability_bode.png", "stability_bode.png", run_stability),
])
def test_the_callback_refuses_exactly_where_the_app_refuses(app, overrides, planted, found, run, compose_cfg,
                                                            app_cfg, tmp_path):
    """What RunGuard finds is what the app's own guard refuses, before anything runs."""
    cfg = compose_cfg(app, overrides)
    assert results_on_disk(app, cfg, tmp_path) == []
    (tmp_path / planted).parent.mkdir(parents=True, exist_ok=True)
    (tmp_path / planted).write_text("an earlier result\n")
    before = _files(tmp_path)
    assert results_on_disk(app, cfg, tmp_path) == [found]
    with pytest.raises(RunDirError, match="refusing to overwrite"):
        run(app_cfg(app, overrides), tmp_path)  # the app's typed config (entry.to_typed)
    assert _files(tmp_path) == before


def _failed(exc, mode=RunMode.RUN):
    ret = JobReturn(status=JobStatus.FAILED)
    ret.return_value = exc
    cfg = OmegaConf.create({"hydra": {"mode": mode}})
    return ret, cfg


@pytest.mark.parametrize("exc", [ConfigError("sim.dt must be > 0 s, got -1.0"), RunDirError("x holds results"),
                                 FileNotFoundError("policy: no policy file at p.pt")])
def test_user_errors_become_compact_with_their_cause(exc):
    ret, cfg = _failed(exc)
    RunGuard("evaluate").on_job_end(cfg, ret)
    with pytest.raises(AppError) as err:
        _ = ret.return_value
    assert str(err.value) == f"{type(exc).__name__}: {exc}" and err.value.__cause__ is exc


def test_internal_errors_keep_their_traceback():
    exc = RuntimeError("a bug")
    ret, cfg = _failed(exc)
    RunGuard("train").on_job_end(cfg, ret)
    with pytest.raises(RuntimeError, match="a bug"):
        _ = ret.return_value


def test_config_differences_name_each_key():
    stored = {"seed": 0, "sim": {"dt": 0.1, "duration": 20.0}, "resume": False, "cases": {}}
    now = {"seed": 1, "sim": {"dt": 0.1, "duration": 30.0}, "resume": True, "cases": {}, "zooms": []}
    assert config_differences(stored, now) == ["seed: 0 on disk, 1 now", "sim.duration: 20.0 on disk, 30.0 now",
                                               "zooms: '<absent>' on disk, [] now"]


def _finished_job(compose_cfg, app_cfg, out, over):
    """A finished evaluation with its provenance, as the app leaves it."""
    cfg = compose_cfg("evaluate", over)
    run_evaluation(app_cfg("evaluate", over), out)
    (out / ".hydra").mkdir()
    OmegaConf.save(cfg, out / ".hydra" / "config.yaml")
    return cfg


def test_resume_refuses_results_of_another_config_and_touches_nothing(compose_cfg, app_cfg, tmp_path):
    _finished_job(compose_cfg, app_cfg, tmp_path, ["experiment=expt1_constant", *SHORT])
    before = _files(tmp_path)
    other = compose_cfg("evaluate", ["experiment=expt1_constant", *SHORT, "seed=1", "resume=true"])
    with pytest.raises(RunDirError, match=r"was run with another config.*\n  seed: 0 on disk, 1 now"):
        run_evaluation_job(other, tmp_path)
    assert _files(tmp_path) == before
    same = compose_cfg("evaluate", ["experiment=expt1_constant", *SHORT, "resume=true"])
    assert run_evaluation_job(same, tmp_path) == json.loads((tmp_path / "metrics.json").read_text())
    assert _files(tmp_path) == before  # skipped: nothing rewritten


def test_resume_refuses_a_finished_job_whose_policy_is_newer(compose_cfg, app_cfg, tmp_path):
    policy = tmp_path / "policy.pt"
    policy.write_text("stands in for a policy file; the job below runs the pid")
    out = tmp_path / "job"
    out.mkdir()
    _finished_job(compose_cfg, app_cfg, out, ["experiment=expt1_constant", *SHORT, f"policy={policy}"])
    later = time.time() + 10
    os.utime(policy, (later, later))  # retrained after the evaluation finished
    cfg = compose_cfg("evaluate", ["experiment=expt1_constant", *SHORT, f"policy={policy}", "resume=true"])
    with pytest.raises(RunDirError, match="changed after this job finished"):
        run_evaluation_job(cfg, out)


def test_resume_of_results_without_provenance_is_refused(compose_cfg, app_cfg, tmp_path):
    run_evaluation(app_cfg("evaluate", ["experiment=expt1_constant", *SHORT]), tmp_path)
    cfg = compose_cfg("evaluate", ["experiment=expt1_constant", *SHORT, "resume=true"])
    with pytest.raises(RunDirError, match="holds results but no .hydra/config.yaml"):
        run_evaluation_job(cfg, tmp_path)


def test_failed_jobs_are_listed_once(tmp_path, capsys):
    guard = RunGuard("evaluate")
    guard.on_multirun_start(OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path)}}}))
    for num in (3, 1):
        cfg = OmegaConf.create({"hydra": {"mode": RunMode.MULTIRUN, "runtime": {"output_dir": str(tmp_path / str(num))},
                                          "job": {"num": num}, "sweep": {"dir": str(tmp_path)}}})
        guard.on_job_end(cfg, _failed(ConfigError(f"bad {num}"), RunMode.MULTIRUN)[0])
    assert (tmp_path / "1" / "error.txt").read_text().startswith("ConfigError: bad 1")
    failed = guard.report_failures()
    assert [f["num"] for f in failed] == [1, 3] and guard.report_failures() == []
    err = capsys.readouterr().err
    assert "2 job(s) of this multirun failed:" in err and "job 3" in err and "ConfigError: bad 3" in err


def test_stability_resume_skips_a_finished_analysis_redoes_an_unfinished_one_refuses_another(compose_cfg, tmp_path):
    """``stability ... resume=true`` (make reproduce-stability run again): the evaluate rules."""
    from valve_torchrl.apps import run_stability_job

    over = ["controller=pid", "sim.duration=300", "figures=false"]
    cfg = compose_cfg("stability", over)
    first = run_stability_job(cfg, tmp_path)
    (tmp_path / ".hydra").mkdir()
    OmegaConf.save(cfg, tmp_path / ".hydra" / "config.yaml")
    before = _files(tmp_path)
    again = compose_cfg("stability", [*over, "resume=true"])
    assert run_stability_job(again, tmp_path) == json.loads((tmp_path / "stability.json").read_text())
    assert _files(tmp_path) == before  # finished: skipped, nothing rewritten
    (tmp_path / "stability.json").unlink()  # killed between its two result files
    redone = run_stability_job(again, tmp_path)
    assert json.dumps(redone, sort_keys=True, default=str) == json.dumps(first, sort_keys=True, default=str)
    before = _files(tmp_path)
    other = compose_cfg("stability", [*over, "seed=3", "resume=true"])
    with pytest.raises(RunDirError, match=r"was run with another config.*\n  seed: 0 on disk, 3 now"):
        run_stability_job(other, tmp_path)
    assert _files(tmp_path) == before


def test_a_figure_cut_by_a_kill_is_not_a_finished_result(tmp_path):
    """matplotlib writes a PNG in place: resume counts a figure only when its last chunk is there."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from valve_torchrl.apps import whole_file

    fig = plt.figure()
    fig.savefig(tmp_path / "whole.png")
    plt.close(fig)
    data = (tmp_path / "whole.png").read_bytes()
    (tmp_path / "cut.png").write_bytes(data[: len(data) // 2])
    (tmp_path / "doc.json").write_text("{}")
    assert whole_file(tmp_path / "whole.png") and whole_file(tmp_path / "doc.json")
    assert not whole_file(tmp_path / "cut.png") and not whole_file(tmp_path / "absent.png")


def test_an_unreadable_metrics_json_is_not_a_finished_evaluation(tmp_path):
    """A truncated metrics.json counted as finished, so resume skipped the job and kept the bad file."""
    from valve_torchrl.apps import _evaluation_finished

    cfg = OmegaConf.create({"figures": False})
    (tmp_path / "metrics.json").write_text('{"ddpg": {"iae": 12.5}}')
    assert _evaluation_finished(cfg, tmp_path)
    (tmp_path / "metrics.json").write_text('{"ddpg": {"ia')
    assert not _evaluation_finished(cfg, tmp_path)


def _job_cfg(out, num, resume):
    return OmegaConf.create({"resume": resume, "cases": {},
                             "hydra": {"mode": RunMode.MULTIRUN, "output_subdir": None, "runtime": {"output_dir": str(out)},
                                       "job": {"num": num}, "sweep": {"dir": str(out.parent)},
                                       "overrides": {"task": ["resume=true"]}}})


def test_a_refused_resume_of_a_finished_job_leaves_no_error_txt(tmp_path):
    """A user error in a directory that held results (a bad value given to resume=true over a finished
    multirun) leaves it as it was; the same error in a fresh directory is recorded in error.txt."""
    finished, fresh = tmp_path / "0", tmp_path / "1"
    (finished / ".hydra").mkdir(parents=True)
    (finished / ".hydra" / "config.yaml").write_text("seed: 0\n")
    (finished / "metrics.json").write_text("{}\n")
    fresh.mkdir()
    before = _files(finished)
    guard = RunGuard("evaluate")
    guard.on_multirun_start(OmegaConf.create({"hydra": {"sweep": {"dir": str(tmp_path)}}}))
    for num, out in enumerate((finished, fresh)):
        cfg = _job_cfg(out, num, resume=True)
        if out is finished:
            guard.on_job_start(cfg)  # keeps the finished run's provenance; writes nothing
        guard.on_job_end(cfg, _failed(ConfigError("sim.duration must be > 0 s, got -5.0"), RunMode.MULTIRUN)[0])
    assert _files(finished) == before
    assert (fresh / "error.txt").read_text().startswith("ConfigError: sim.duration must be > 0 s")
    assert [f["num"] for f in guard.report_failures()] == [0, 1]  # both are still listed as failed


def test_a_job_that_succeeds_removes_an_earlier_error_txt(tmp_path):
    out = tmp_path / "0"
    out.mkdir()
    (out / "error.txt").write_text("ConfigError: an earlier attempt\n")
    guard = RunGuard("evaluate")
    guard.on_job_end(_job_cfg(out, 0, resume=False), JobReturn(status=JobStatus.COMPLETED))
    assert not (out / "error.txt").exists()


def test_the_frontier_app_is_guarded_by_its_own_results(compose_cfg, tmp_path):
    from valve_torchrl.frontier_evaluation import RESULT_FILES

    cfg = compose_cfg("frontier", ["experiment=expt1_constant"])
    assert results_on_disk("frontier", cfg, tmp_path) == []
    (tmp_path / "frontier.csv").write_text("an earlier front\n")
    (tmp_path / ".frontier.partial.json").write_text("{}")  # a partial file is not a result
    assert results_on_disk("frontier", cfg, tmp_path) == ["frontier.csv"] and "frontier.csv" in RESULT_FILES


@pytest.mark.parametrize("app", ["train", "evaluate", "stability", "frontier", "report"])
def test_every_app_registers_the_guard_for_its_own_results(app):
    """Hydra's own provenance writing is off and RunGuard, named for the app, writes it instead."""
    import yaml

    from valve_torchrl.apps import APPS
    from valve_torchrl.config import CONF_DIR

    hydra = yaml.safe_load((CONF_DIR / f"{app}.yaml").read_text())["hydra"]
    assert hydra["output_subdir"] is None
    guard = hydra["callbacks"]["run_guard"]
    assert guard == {"_target_": "valve_torchrl.apps.RunGuard", "app": app} and app in APPS
