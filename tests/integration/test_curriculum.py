"""Graded Learning: chained stages, resume across stages, promotion, and refused curricula."""

import pytest
import torch

from valve_torchrl.checkpoint import load_checkpoint
from valve_torchrl.config import ConfigError
from valve_torchrl.train import plot_learning_curves
from valve_torchrl.training.curriculum import run_training
from valve_torchrl.training.stage import _promotion

TWO = ["curriculum=graded", "curriculum.stages=[{grade:I_1,episodes:20},{grade:II,episodes:20}]",
       "env.num_envs=10", "agent.compile=false", "train.progress=false", "train.validate_every=20",
       "train.checkpoint_every=10", "logger=none"]


class Interrupt(Exception):
    pass


def test_two_stages_chain_their_checkpoints(app_cfg, tmp_path):
    starts = []
    drawn = []
    run_training(app_cfg("train", TWO), tmp_path,
                 on_start=lambda loss: starts.append({k: v.clone() for k, v in loss.state_dict().items()}),
                 plot_curves=lambda csvs, png, title: drawn.append((list(csvs), png, title)) or plot_learning_curves(csvs, png, title))
    s1, s2 = tmp_path / "stages" / "01_I_1", tmp_path / "stages" / "02_II"
    for d in (s1, s2):
        assert (d / "checkpoint.pt").is_file() and (d / "policy.pt").is_file() and (d / "metrics.csv").is_file()
    assert (tmp_path / "policy.pt").read_bytes() == (s2 / "policy.pt").read_bytes()
    # The train app's plotter got both stages' logs, and drew the figure beside training.json.
    assert drawn == [([s1 / "metrics.csv", s2 / "metrics.csv"], tmp_path / "learning_curves.png", "graded, seed 0")]
    assert (tmp_path / "learning_curves.png").stat().st_size > 0
    end1 = load_checkpoint(s1 / "checkpoint.pt")
    for k, v in end1["loss"].items():  # stage 2 starts where stage 1 ended, targets included
        assert torch.equal(starts[1][k], v), k
    assert any(not torch.equal(starts[0][k], v) for k, v in end1["loss"].items())
    # The exploration state carries over: stage 2's sigma continues stage 1's decay.
    end2 = load_checkpoint(s2 / "checkpoint.pt")
    assert int(end2["exploration"]["decay_steps"]) == 2 * int(end1["exploration"]["decay_steps"])


def test_resume_in_stage_two_matches_an_uninterrupted_run(app_cfg, tmp_path):
    run_training(app_cfg("train", TWO), tmp_path / "whole")

    def kill(counters):
        if counters["episodes"] == 10 and counters["frames"] > 0 and len(counters["returns"]) == 10:
            kill.calls += 1
            if kill.calls == 2:  # the second stage's first checkpoint
                raise Interrupt

    kill.calls = 0
    with pytest.raises(Interrupt):
        run_training(app_cfg("train", TWO), tmp_path / "killed", on_round=kill)
    run_training(app_cfg("train", [*TWO, "resume=true"]), tmp_path / "killed")
    a = load_checkpoint(tmp_path / "whole" / "stages" / "02_II" / "checkpoint.pt")["loss"]
    b = load_checkpoint(tmp_path / "killed" / "stages" / "02_II" / "checkpoint.pt")["loss"]
    for k in a:
        assert torch.equal(a[k], b[k]), k


def test_resuming_a_finished_curriculum_leaves_its_policy_untouched(app_cfg, tmp_path):
    # What was computed from policy.pt (a frontier, an evaluation) must stay newer than it, so that
    # the pipelines' "older than the policy" checks hold after a rerun of a finished study.
    run_training(app_cfg("train", TWO), tmp_path)
    policy = tmp_path / "policy.pt"
    before = (policy.stat().st_mtime_ns, policy.read_bytes())
    run_training(app_cfg("train", [*TWO, "resume=true"]), tmp_path)
    assert (policy.stat().st_mtime_ns, policy.read_bytes()) == before


def test_promotion_rule_on_a_stubbed_return_sequence():
    rets = [float(i) for i in range(100)]  # mean of the last 50 at episode n is n - 25.5
    assert _promotion(rets[:49], 10.0, 50) is None  # not before the window is full
    assert _promotion(rets[:50], 24.5, 50) is not None  # mean(0..49) = 24.5 reaches it
    assert _promotion(rets[:50], 24.6, 50) is None
    assert _promotion(rets[:60], 34.5, 50) is not None and _promotion(rets[:59], 34.5, 50) is None
    assert _promotion(rets, None, 50) is None


def test_scaled_budgets_by_hand():
    from valve_torchrl.training.curriculum import scaled_budget

    # 100 x 0.07 is 7.000000000000001 in floating point: ceil alone made it 8
    assert scaled_budget(100, 0.07) == 7
    assert (scaled_budget(930, 0.2), scaled_budget(8430, 0.2), scaled_budget(930, 0.002), scaled_budget(5, 0.01)) == \
        (186, 1686, 2, 1)


def test_a_promotion_that_cannot_fire_is_named(app_cfg, caplog):
    import logging

    from valve_torchrl.training.curriculum import plan_stages

    over = [*TWO, "curriculum.stages=[{grade:I_1,episodes:30,promote_at:20},{grade:II,episodes:10}]"]
    with caplog.at_level(logging.WARNING, logger="valve_torchrl.training.curriculum"):
        plan_stages(app_cfg("train", over))
    assert ("01_I_1: promote_at = 20 can never promote: its budget of 30 episodes is below "
            "curriculum.promote_window = 50") in caplog.text


def test_promotion_is_checked_at_every_episode_of_a_round():
    """Two rounds of 50: the window of episodes 3-52 has mean (23 x 0 + 25 x 1700 + 2 x 2000) / 50
    = 930 >= 900, first; checked at the round's end alone (episodes 51-100, mean 400) it was missed."""
    rets = [0.0] * 25 + [1700.0] * 25 + [2000.0] * 10 + [0.0] * 40
    assert _promotion(rets[:50], 900.0, 50, n_new=50) is None  # round 1: mean 850
    reason = _promotion(rets, 900.0, 50, n_new=50)
    assert reason == "mean return 930.0 over episodes 3-52 reached promote_at = 900"
    assert _promotion(rets, 900.0, 50, n_new=1) is None  # the last window alone: 400


def test_promotion_ends_a_stage_early_and_says_why(app_cfg, tmp_path):
    over = [*TWO, "curriculum.stages=[{grade:I_1,episodes:60,promote_at:-1000},{grade:II,episodes:10}]",
            "curriculum.promote_window=20"]
    summary = run_training(app_cfg("train", over), tmp_path)
    first = summary["stages"][0]
    assert first["promoted"] and first["episodes"] == 20  # the first full window already qualifies
    assert "reached promote_at = -1000" in first["reason"]
    assert summary["stages"][1]["episodes"] == 10


@pytest.mark.parametrize(("override", "match"), [
    ("curriculum.stages=[{grade:I_1,episodes:10},{grade:VII,episodes:10}]", r"unknown grade 'VII'; options are"),
    ("curriculum.stages=[]", r"curriculum.stages must hold at least one stage"),
    ("curriculum.stages=[{grade:I_1,episodes:-5}]", r"curriculum.stages\[0\].episodes must be >= 1, got -5"),
    ("curriculum.budget_scale=0", r"curriculum.budget_scale must be > 0"),
])
def test_bad_curriculum_is_refused_before_training(override, match, app_cfg, tmp_path):
    with pytest.raises(ConfigError, match=match):
        run_training(app_cfg("train", [*TWO, override]), tmp_path)
    assert not any(tmp_path.iterdir())


def test_graded_and_direct_budgets(app_cfg):
    from valve_torchrl.training.curriculum import plan_stages

    graded = plan_stages(app_cfg("train", ["curriculum=graded"]))
    direct = plan_stages(app_cfg("train", ["curriculum=direct"]))
    assert [s.grade.name for s in graded] == ["I_1", "I_2", "II", "III", "IV", "V", "VI"]
    assert [s.episodes for s in graded] == [930, 2000, 1000, 1000, 1000, 500, 2000]
    assert sum(s.episodes for s in graded) == 8430 == sum(s.episodes for s in direct)
    assert [(s.L, round(s.f_s, 4), round(s.f_d, 4)) for s in graded][3] == (1.5, 4.2, 1.762)
    quick = plan_stages(app_cfg("train", ["curriculum=graded", "curriculum.budget_scale=0.05"]))
    assert [s.episodes for s in quick] == [47, 100, 50, 50, 50, 25, 100]


# The paper's Graded-Learning table (SPEC section 2): delay L and the friction fraction of the
# nominal fS = 8.40, fD = 3.524, stage by stage.
PAPER_GRADES = [("I_1", 0.1, 1 / 10), ("I_2", 0.1, 1 / 10), ("II", 0.5, 1 / 5), ("III", 1.5, 1 / 2),
                ("IV", 1.5, 2 / 3), ("V", 2.0, 2 / 3), ("VI", 2.5, 1.0)]


def _physics(stages):
    """Each stage's (grade, L, fS, fD) as the env it trains on holds them."""
    from valve_torchrl.training.stage import make_stage_env

    out = []
    for s in stages:
        L, f_s, f_d = make_stage_env(s.cfg, seed=0).base_env.params[0].tolist()  # float32, as the env keeps them
        assert (L, f_s, f_d) == pytest.approx((s.L, s.f_s, s.f_d), rel=1e-6)
        out.append((s.grade.name, s.L, s.f_s, s.f_d))
    return out


def test_the_stages_follow_the_paper_grades(app_cfg):
    from valve_torchrl.training.curriculum import plan_stages

    got = _physics(plan_stages(app_cfg("train", ["curriculum=graded"])))
    for (name, L, fS, fD), (g, L_ref, frac) in zip(got, PAPER_GRADES, strict=True):
        assert name == g and L == L_ref
        assert fS == pytest.approx(8.40 * frac, rel=1e-12) and fD == pytest.approx(3.524 * frac, rel=1e-12)


@pytest.mark.parametrize(("overrides", "fixed"), [
    (["valve.fS=9", "valve.fD=0.2"], {"fS": 9.0, "fD": 0.2}),
    (["plant.L=1.25"], {"L": 1.25}),
    (["valve.fS=9", "valve.fD=0.2", "plant.L=0.7"], {"fS": 9.0, "fD": 0.2, "L": 0.7}),
])
def test_command_line_physics_hold_in_every_stage(overrides, fixed, app_cfg):
    """The override bug: valve.fS, valve.fD and plant.L on the command line apply to every stage of
    a curriculum (they were silently ignored); the keys not given still follow each grade."""
    from valve_torchrl.training.curriculum import plan_stages

    got = _physics(plan_stages(app_cfg("train", ["curriculum=graded", *overrides])))
    for (_, L, fS, fD), (_, L_ref, frac) in zip(got, PAPER_GRADES, strict=True):
        assert L == fixed.get("L", L_ref)
        assert fS == pytest.approx(fixed.get("fS", 8.40 * frac), rel=1e-12)
        assert fD == pytest.approx(fixed.get("fD", 3.524 * frac), rel=1e-12)


def test_a_trained_curriculum_records_the_command_line_physics(app_cfg, tmp_path):
    short = [*TWO, "curriculum.stages=[{grade:I_1,episodes:10},{grade:II,episodes:10}]"]
    summary = run_training(app_cfg("train", [*short, "valve.fS=3.0", "valve.fD=0.5", "plant.L=0.3"]), tmp_path)
    assert [(s["grade"], s["L"], s["fS"], s["fD"]) for s in summary["stages"]] == \
        [("I_1", 0.3, 3.0, 0.5), ("II", 0.3, 3.0, 0.5)]


def test_an_override_that_breaks_one_stage_is_refused_naming_the_stage(app_cfg, tmp_path):
    # fD = 2 is fine against the nominal fS = 8.4, but not against grade I.1's fS = 0.84.
    with pytest.raises(ConfigError, match=r"valve.fD must be <= valve.fS = 0.84.*got 2.0 \(in curriculum stage 1, "
                                          r"grade I_1\)"):
        run_training(app_cfg("train", [*TWO, "valve.fD=2"]), tmp_path)
    assert not any(tmp_path.iterdir())


def test_the_run_level_grade_of_a_curriculum_is_not_checked_against_its_stages(app_cfg, tmp_path):
    """valve.fS=1 holds in grades I.1 and II (fD 0.35 and 0.70) but not in the nominal grade (fD 3.524),
    which no stage of the curriculum trains on: the run was refused by it, naming no stage."""
    from valve_torchrl.training.curriculum import plan_stages

    stages = plan_stages(app_cfg("train", [*TWO, "valve.fS=1"]))
    assert [(st.name, st.cfg.valve.fS, round(st.cfg.valve.fD, 4)) for st in stages] == \
        [("01_I_1", 1.0, 0.3524), ("02_II", 1.0, 0.7048)]
    # the graded curriculum's grade IV (fD 2.349) cannot take fS = 2: refused naming that stage
    with pytest.raises(ConfigError, match=r"valve.fD must be <= valve.fS = 2.0.*\(in curriculum stage 5, grade IV\)"):
        plan_stages(app_cfg("train", ["curriculum=graded", "valve.fS=2"]))
