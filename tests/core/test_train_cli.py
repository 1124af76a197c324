"""`hnrn train ddpg`'s training options are generated from TrainConfig (hnrn_core/config_args.py):
every field is an option, no options give the shipped actor's recipe (hnrn_core/training/recipes.py)
and each shipped actor's recorded command is its variant's recipe, and a value given on the
command line lands in its field."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, replace

import pytest

from hnrn_core.config_args import Flag, add_config_arguments, config_fields, config_from_args, field_docs, first_sentence
from hnrn_core.errors import UserError
from hnrn_core.training.ddpg_loop import TrainConfig

NOT_ON_THE_COMMAND_LINE: set[str] = set()
"""TrainConfig fields deliberately without an option (none)."""


def parser(module: str = "tools.train_ddpg") -> argparse.ArgumentParser:
    import importlib

    p = argparse.ArgumentParser()
    importlib.import_module(module).add_arguments(p)
    return p


def config(*argv: str) -> TrainConfig:
    from tools.train_ddpg import train_config

    return train_config(parser().parse_args(list(argv)))


def test_every_field_has_an_option_with_help():
    actions = {a.dest: a for a in parser()._actions}
    fields = {name for name, *_ in config_fields(TrainConfig())}
    assert fields - NOT_ON_THE_COMMAND_LINE <= set(actions), sorted(fields - set(actions))
    for name in fields - NOT_ON_THE_COMMAND_LINE:
        assert actions[name].help and len(actions[name].help) > 10, name


def test_no_options_give_the_shipped_actors_recipe_and_a_variant_its_own():
    from hnrn_core.training.recipes import RECIPES, recipe

    assert config() == recipe("memory") != TrainConfig()
    assert config() == config("--scenarios", ",".join(recipe().scenario_mix), "--prior", "orca")
    for variant in RECIPES:
        assert config("--variant", variant) == recipe(variant)
        assert recipe(variant).variant == variant
    # Fig 4's collision-only regime is the paper's trainer at TrainConfig's own values
    assert config("--regime", "collision-only") == TrainConfig()
    assert config("--regime", "collision-only", "--updates", "40") == replace(TrainConfig(), updates=40)


def test_a_fleet_trains_the_recipe_and_its_two_worlds_cycle_through_the_crowds_and_the_rest():
    from deploy.train_distributed import world_layouts
    from hnrn_core.training.recipes import recipe

    fleet = config("--distributed")
    assert fleet == recipe()
    assert world_layouts(fleet, 2) == ["random-32,random-24,random-20",
                                       "dense-16,parked-16,ring-12,ring-8,parked-8,ring-4,ring-2"]
    assert config("--distributed", "--scenarios", "ring-4,ring-8").scenario_mix == ("ring-4", "ring-8")


def test_an_option_given_replaces_its_field_of_the_variants_recipe_even_at_the_shown_default():
    from hnrn_core.training.recipes import recipe

    # -50 is the shown default (the memory recipe's); given with --variant hnrn it still counts
    assert recipe("hnrn").collision_penalty != -50.0
    got = config("--variant", "hnrn", "--collision-penalty", "-50", "--noise", "0.2")
    assert got == replace(recipe("hnrn"), collision_penalty=-50.0, noise=0.2)
    assert config("--variant", "plus", "--hidden", "256,256").ddpg.hidden == (256, 256)


def shipped_commands():
    """{weights file: argv after `hnrn train ddpg`} of the shipped actors the collision-only trainer made."""
    import json
    import shlex

    from hnrn_core.policies.hnrn import WEIGHTS_DIR

    out = {}
    for name, entry in json.loads((WEIGHTS_DIR / "MANIFEST.json").read_text()).items():
        argv = shlex.split(entry.get("command", ""))
        if argv[:3] == ["hnrn", "train", "ddpg"] and "--regime" not in argv:
            out[name] = argv[3:]
    return out


def test_every_shipped_actors_recorded_command_is_its_variants_recipe():
    from hnrn_core.training.recipes import recipe

    commands = shipped_commands()
    assert {"actor.npz", "actor_paper.npz", "actor_plus.npz"} <= set(commands)
    for name, argv in commands.items():
        got = config(*argv)
        assert got == recipe(got.variant), name
    assert config(*commands["actor.npz"]) == config()


def test_the_flags_users_know_keep_their_names_and_defaults():
    p = parser()
    by_flag = {s: a for a in p._actions for s in a.option_strings}
    for flag in ("--seed", "--updates", "--max-wall-s", "--duration", "--worlds", "--distributed", "--episode-steps",
                 "--world-steps", "--scenarios", "--behaviour", "--variant", "--movers", "--reward-range-m",
                 "--collision-penalty", "--collision-bootstrap", "--eval-scenarios", "--scan-only-critic", "--prior",
                 "--prior-episodes", "--prior-rounds", "--prior-updates", "--prior-weight", "--critic-warmup", "--noise",
                 "--noise-correlation", "--noise-final", "--learning-starts", "--updates-per-step", "--actor-lr",
                 "--critic-lr", "--tau", "--gamma", "--action-l2", "--hidden", "--eval-every", "--eval-episodes",
                 "--eval-additions", "--checkpoint-every", "--select", "--select-episodes", "--run-dir", "--resume", "--out", "--hmm",
                 "--threads", "--regime", "--json"):
        assert flag in by_flag, flag
    assert by_flag["--hidden"].default == "256,256" and by_flag["--prior"].default == "orca"
    assert by_flag["--reward-range-m"].default == 1.0 and by_flag["--critic-lr"].default == 1e-3
    assert set(by_flag["--variant"].choices) == {"hnrn", "memory", "plus"}
    assert by_flag["--run-dir"].default == "runs/ddpg" and by_flag["--out"].default is None
    assert by_flag["--select"].default == "compare" and set(by_flag["--select"].choices) == {"compare", "best", "final"}


def test_values_given_land_in_their_fields():
    got = config("--seed", "3", "--duration", "12", "--scenarios", "ring-8,dense-4", "--variant", "memory",
                 "--prior", "orca", "--prior-weight", "0.3", "--collision-bootstrap", "--scan-only-critic",
                 "--reward-range-m", "0", "--hidden", "64,32", "--actor-lr", "3e-4", "--eval-scenarios", "circle-4",
                 "--lambda-mode", "expected", "--batch-size", "64")
    from hnrn_core.training.recipes import recipe

    d = recipe("memory")
    want = replace(d, seed=3, max_wall_s=12.0, scenario_mix=("ring-8", "dense-4"), variant="memory", prior="orca",
                   collision_terminal=False, critic_sees_target=False, reward_range_m=None, eval_scenario="circle-4",
                   lambda_mode="expected",
                   ddpg=replace(d.ddpg, anchor_weight=0.3, hidden=(64, 32), actor_lr=3e-4, batch_size=64))
    assert got == want


def test_a_bad_scenario_is_a_user_error():
    with pytest.raises(UserError):
        config("--scenarios", "no-such-layout")


def test_the_regimes_refuse_options_they_do_not_read():
    from tools.train_ddpg import regime_config

    args = parser().parse_args(["--regime", "hybrid", "--movers", "0.5", "--collision-bootstrap"])
    with pytest.raises(UserError, match="--movers, --collision-bootstrap|--collision-bootstrap, --movers"):
        regime_config(args)
    two_stage = parser("tools.train_two_stage").parse_args(["--updates", "40"])
    assert regime_config(two_stage) == replace(TrainConfig(), updates=40)


@dataclass
class _Inner:
    rate: float = 0.5
    """Step size. Longer discussion that the help leaves out."""


@dataclass
class _Outer:
    count: int = 2
    """How many, e.g. two."""
    on: bool = True
    """Whether it runs."""
    inner: _Inner = None  # type: ignore[assignment]

    def __post_init__(self):
        self.inner = self.inner or _Inner(rate=0.25)


def test_the_generator_on_a_small_dataclass():
    assert field_docs(_Outer)["count"] == "How many, e.g. two."
    assert first_sentence(field_docs(_Inner)["rate"]) == "step size"
    with pytest.raises(TypeError, match="defaults to True"):
        add_config_arguments(argparse.ArgumentParser(), _Outer())
    flags = {"on": Flag("--off", clear=True)}
    p = argparse.ArgumentParser()
    add_config_arguments(p, _Outer(), flags)
    assert "step size (default: 0.25)" in p.format_help().replace("\n", " ").replace("  ", " ")
    got = config_from_args(_Outer(), p.parse_args(["--off", "--rate", "2", "--count", "5"]), flags)
    assert (got.count, got.on, got.inner.rate) == (5, False, 2.0)
    with pytest.raises(KeyError):
        add_config_arguments(argparse.ArgumentParser(), _Outer(), {"nope": Flag()})


def test_e2e_rl_options_are_its_config_fields():
    from hnrn_core.training.e2e_rl import E2ETrainConfig
    from tools.train_e2e_rl import default_weights_out, e2e_flags

    p = parser("tools.train_e2e_rl")
    dests = {a.dest for a in p._actions}
    assert {name for name, *_ in config_fields(E2ETrainConfig(), e2e_flags())} <= dests
    assert not {"beams", "history", "arrival", "progress"} & dests  # the baseline's input and reward are fixed
    # the one default that differs: a run exports into its run folder, not over the shipped weights
    assert config_from_args(E2ETrainConfig(), p.parse_args([]), e2e_flags()) == replace(
        E2ETrainConfig(), weights_out=default_weights_out())
    got = config_from_args(E2ETrainConfig(), p.parse_args(["--rows", "64", "--scenarios", "circle-2, random-4",
                                                           "--lr", "1e-3", "--hidden", "32,32"]), e2e_flags())
    assert (got.rows_per_iteration, got.scenarios, got.ppo.lr, got.ppo.hidden) == (64, ("circle-2", "random-4"), 1e-3, (32, 32))


@pytest.mark.parametrize("argv, problem", [(["--learner-worlds", "1"], "add --distributed"),
                                           (["--distributed", "--learner-worlds", "-1"], "0 or more"),
                                           (["--select-episodes", "0"], "1 or more"),
                                           (["--select", "best", "--select-episodes", "5"], "with --select compare")])
def test_learner_worlds_and_the_export_choice_are_checked_before_training(tmp_path, argv, problem):
    from tools.train_ddpg import run

    with pytest.raises(UserError, match=problem):
        run(parser().parse_args([*argv, "--run-dir", str(tmp_path)]))
    assert not (tmp_path / "train.csv").exists()  # refused before anything ran
