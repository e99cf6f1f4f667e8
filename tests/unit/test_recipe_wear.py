"""``recipe=wear_aware`` (issue 15): the wear study's best arm, composed in one word."""

from __future__ import annotations

from omegaconf import OmegaConf

# The arm of the wear study that the recipe is (README "Studies"), as the screen ran it: its sweep
# file, its overrides and the screen's budget (make study-wear BUDGET=0.2). Typed here, not read
# from the recipe: the test is that the two agree.
SCREEN_ARM = ["sweep=wear_obs", "obs=history", "curriculum.budget_scale=0.2"]


def test_the_recipe_composes_its_screen_arm(compose_cfg):
    """Everything the screen arm computed, and nothing else: the same composed config."""
    recipe = OmegaConf.to_container(compose_cfg("train", ["recipe=wear_aware"]), resolve=False)
    arm = OmegaConf.to_container(compose_cfg("train", SCREEN_ARM), resolve=False)
    assert recipe == arm


def test_the_recipe_sets_its_keys(compose_cfg):
    cfg = compose_cfg("train", ["recipe=wear_aware"])
    default = compose_cfg("train")
    assert (cfg.curriculum.name, cfg.obs.name, cfg.obs.k, cfg.curriculum.budget_scale) == ("graded", "history", 4, 0.2)
    assert (default.curriculum.name, default.obs.name) == ("single", "paper")
    # What it leaves: the paper's DDPG, action and reward.
    assert (cfg.algo.name, cfg.action.name, cfg.reward.travel_weight) == ("ddpg", "absolute", 0.0)
    # A key on the command line still wins over the recipe.
    assert compose_cfg("train", ["recipe=wear_aware", "seed=7"]).seed == 7
    assert compose_cfg("train", ["recipe=wear_aware", "curriculum.budget_scale=1"]).curriculum.budget_scale == 1
