"""`hnrn train ddpg`: train HNRN's collision-avoidance actor, with a progress bar, CSV + PNG
curves, periodic checkpoints (`--resume`), and export of the actor (npz) and checkpoint (pt) to
RUN_DIR/weights (with the HMM: `hnrn evaluate --weights-dir RUN_DIR/weights` runs it), and to
`--out` when named (never over the shipped weights otherwise). One loop (hnrn_core/training/ddpg_loop.py), two samplers: worlds
stepped in this process, or with `--distributed` agent processes over Zenoh fed by `--worlds`
world services, this process their learner (deploy/train_distributed.py). `--regime hybrid|two-stage` hands over
to the Fig 4 comparison regimes (hnrn_core.training.regimes)."""

from __future__ import annotations

import json
import shutil
import sys
from dataclasses import asdict
from pathlib import Path


def train_flags() -> dict:
    """How TrainConfig's fields (and its DDPGConfig's) appear as `hnrn train ddpg` options where
    not `--field-name` with the field's type, default and docstring (hnrn_core/config_args.py)."""
    from hnrn_core.config_args import Flag, comma_list
    from hnrn_core.policies.scripted import AVOIDANCES
    from hnrn_core.training.memory import VARIANTS
    from hnrn_core.training.training_scenarios import parse_eval_scenarios, parse_scenario_mix

    return {
        "max_wall_s": Flag(("--max-wall-s", "--duration")),
        "scenario_mix": Flag("--scenarios", to_field=parse_scenario_mix, show=",".join,
                             help="scenario mix: registry names, ring-N, crossing-N, dense-N (default: %(default)s)"),
        "behaviour": Flag(choices=("hnrn", "actor")),
        "variant": Flag(choices=VARIANTS, help=(
            "hnrn: the paper's scan-only actor (collision-only reward; exports actor_paper.npz, ddpg_paper.pt, "
            "which hnrn-paper and ddpg run); memory: the shipped hnrn actor (scan history, target command, "
            "velocity and lambda_s in; progress + arrival + collision reward, inside the deployed fused loop; "
            "exports actor.npz, ddpg.pt); plus: the hnrn-plus residual actor (exports actor_plus.npz, ddpg_plus.pt)")),
        "lambda_mode": Flag(choices=("rank", "expected")),
        "reward_range_m": Flag(parse=float, show=lambda v: v or 0.0, to_field=lambda v: float(v) if v else None,
                               help="eq-5 coverage of the reward on the scan clipped at this range, m "
                                    "(default: %(default)s; 0 = the full range)"),
        "collision_terminal": Flag("--collision-bootstrap", clear=True, help=(
            "a collision ends the robot's episode but is not terminal for the value (see TrainConfig.collision_terminal)")),
        "critic_sees_target": Flag("--scan-only-critic", clear=True, help=(
            "variant hnrn: the critic sees the scan only, like the actor (default: it also sees the target command "
            "and velocity)")),
        "prior": Flag(choices=("none", "orca", *AVOIDANCES), show=lambda v: v or "none",
                      to_field=lambda v: "" if v == "none" else v, help=(
            "start the actor before DDPG: orca = DAgger of orca-tuned's crossings into the actor's part of eq 9 "
            "(variant memory; hnrn_core/training/distill.py), or imitate a scripted avoidance "
            "(hnrn_core/policies/scripted.py); none: a random actor (default: %(default)s)")),
        "eval_scenario": Flag("--eval-scenarios", to_field=parse_eval_scenarios),
        "hidden": comma_list(int, help="hidden layer sizes, comma-separated (default: %(default)s)"),
        "anchor_weight": Flag("--prior-weight", help=(
            "weight of the squared distance to the imitated prior actor in the actor loss (TD3+BC style; "
            "default: %(default)s)")),
        "stale_anchor_weight": Flag("--stale-prior-weight", help=(
            "the anchor's weight (at least --prior-weight) while the robots' actor lags the trainer's by more than "
            "--stale-after updates, as a fleet's checked actor does (TrainConfig.stale_anchor_weight says why; "
            "default: %(default)s)")),
        "stale_after": Flag(help="updates the robots' actor may lag the trainer's before --stale-prior-weight applies; "
                                 "in-process it lags at most --sync-every x --updates-per-step (default: %(default)s)"),
    }


def train_config(args):
    """The TrainConfig that `hnrn train ddpg` options describe: the recipe of `--variant` (the
    shipped `hnrn` actor's unless named; hnrn_core/training/recipes.py, in-process and
    `--distributed` alike), or with `--regime` TrainConfig() (Fig 4's runs), each option given
    replacing its field."""
    from hnrn_core.config_args import config_from_args, given_options
    from hnrn_core.training.ddpg_loop import TrainConfig
    from hnrn_core.training.recipes import recipe

    if getattr(args, "regime", None) is not None:  # Fig 4's regimes: TrainConfig's own values
        base = TrainConfig()
    else:
        base = recipe(args.variant)
    return config_from_args(base, args, train_flags(), only=given_options(args))


def regime_config(args):
    """The TrainConfig of `--regime hybrid|two-stage`: TrainConfig() with the options given,
    refusing those the regimes do not read."""
    from hnrn_core.config_args import changed_fields, given_options, option_name
    from hnrn_core.errors import UserError
    from hnrn_core.training.ddpg_loop import TrainConfig
    from hnrn_core.training.regimes import REGIME_UNUSED

    cfg, flags, given = train_config(args), train_flags(), given_options(args)  # --regime set: TrainConfig()'s base
    unused = ([n for n in REGIME_UNUSED if n in given] if given is not None
              else changed_fields(cfg, TrainConfig(), REGIME_UNUSED))
    if unused:
        raise UserError(f"--regime {args.regime} does not use {', '.join(option_name(n, flags) for n in unused)} "
                        "(options of the collision-only trainer): drop them")
    return cfg


def add_arguments(p) -> None:
    from hnrn_core.config_args import add_config_arguments
    from hnrn_core.training.recipes import recipe

    g = p.add_argument_group("run")
    g.add_argument("--regime", choices=["collision-only", "hybrid", "two-stage"], default=None,
                   help="one of Fig 4's training regimes, from TrainConfig's own values rather than a recipe: "
                        "collision-only = the paper's HNRN trainer (with the options below), hybrid / two-stage = the "
                        "end-to-end comparisons (default: none, the HNRN trainer with the recipe of --variant)")
    g.add_argument("--distributed", action="store_true",
                   help="the same training with its experience from agent processes over Zenoh (one per robot), fed by "
                        "--worlds world services in lockstep (each cycles through its share of --scenarios, largest "
                        "first: with 2 worlds the crowds and the rest); "
                        "this process is their learner and, after each periodic evaluation, publishes its actor to "
                        "them only when it beats theirs on the same fresh seeds")
    g.add_argument("--max-lead-steps", type=int, default=None, metavar="N",
                   help="--distributed: a world runs at most N steps ahead of the last of its steps the trainer took, "
                        "so the trainer keeps its own update-to-data ratio however slow its updates (default 8, "
                        "at least 4; 0: the worlds run free)")
    g.add_argument("--learner-worlds", type=int, default=0, metavar="N",
                   help="--distributed: N worlds the learner also steps itself with the trainer's current actor, for "
                        "on-policy rows beside the fleet's (whose agents run only checked actors); the fleet never "
                        "gets an unchecked actor (default 0)")
    g.add_argument("--json", action="store_true", help="print the summary as one JSON line (it names the weights directory)")
    g.add_argument("--eval-additions", action="store_true",
                   help="evaluate (and choose the best actor) with the deployed policy's additions: stall recovery, speed guard, "
                        "lambda_s cap (default: the paper's bare hierarchy)")
    g.add_argument("--select", choices=["compare", "best", "final"], default="compare",
                   help="which actor to export: compare (default) evaluates the run's best and last actors with the "
                        "deployed policy, stall recovery included, on --select-episodes fresh episodes of each "
                        "evaluation scenario and exports the better (hnrn_core/training/selection.py); best: the best "
                        "periodic evaluation (with --distributed, the actor the agents run, each of which beat the one "
                        "before on fresh seeds); final: the last. Fig 4's --regime runs take compare as best")
    g.add_argument("--select-episodes", type=int, default=None, metavar="N",
                   help="--select compare: episodes of each evaluation scenario per candidate (default: 40)")
    g.add_argument("--run-dir", default="runs/ddpg", help="checkpoint, CSV and PNG go here (default: %(default)s)")
    g.add_argument("--resume", action="store_true", help="continue from RUN_DIR/checkpoint.pt")
    g.add_argument("--out", default=None,
                   help="also export to this weights directory, e.g. hnrn_core/weights to replace the shipped actor "
                        "(default: none; RUN_DIR/weights is always written)")
    g.add_argument("--hmm", default=None, help="hazard model for the behaviour policy (default: OUT/hmm.npz, else the shipped one)")
    g.add_argument("--threads", type=int, default=1, help="torch threads (default 1: the machine is shared)")
    add_config_arguments(p, recipe(), train_flags(), title=(
        "training (TrainConfig, hnrn_core/training/ddpg_loop.py). The defaults shown are the shipped hnrn actor's "
        "recipe (hnrn_core/training/recipes.py): `hnrn train ddpg` alone trains it. --variant hnrn / plus start "
        "from the recipe of hnrn-paper's / hnrn-plus' actor instead; --regime (Fig 4's runs) from TrainConfig's "
        "own values. Each option given replaces one field"))


def stop_on_sigterm() -> None:
    """SIGTERM stops a training run as Ctrl-C does: the trainer writes its checkpoint and final
    actor first (`--resume` goes on from there), instead of dying with the work since the last
    periodic checkpoint."""
    import signal
    import threading

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, interrupt)


def choose_exported_actor(args, cfg, run_dir: Path, hmm_path: Path):
    """`--select`'s choice between the run's best and last actors (a progress bar while compared)."""
    from tqdm import tqdm

    from hnrn_core.training.selection import SELECT_EPISODES, choose_export

    episodes = SELECT_EPISODES if args.select_episodes is None else args.select_episodes
    n_scenarios = len([s for s in cfg.eval_scenario.split(",") if s.strip()])
    with tqdm(total=2 * episodes * n_scenarios, desc="select", unit="ep", mininterval=2.0,
              disable=args.select != "compare") as bar:
        choice = choose_export(run_dir, args.select, cfg.variant, hmm_path, cfg.eval_scenario, episodes,
                               on_episode=lambda: bar.update(1))
    if choice.keys:
        shown = "; ".join(f"{name}: success {k[0]:.3f}, robots home {k[1]:.4f}, last arrival {-k[2]:.1f} s"
                          for name, k in choice.keys.items())
        print(f"exporting {choice.chosen} ({shown}; {episodes} episodes of {cfg.eval_scenario} each)",
              file=sys.stderr)
    return choice


def run(args) -> int:
    from hnrn_core.errors import UserError

    if args.regime not in (None, "collision-only"):
        try:
            from hnrn_core.training.regimes import train_regime
        except ModuleNotFoundError as exc:
            raise UserError(f"regime {args.regime!r} needs hnrn_core.training.regimes, not in this build ({exc.name} missing)") from exc
        return int(train_regime(args, regime_config(args)) or 0)

    import torch
    from threadpoolctl import threadpool_limits
    from tqdm import tqdm

    stop_on_sigterm()

    from hnrn_core.policies.hazard import HazardModel
    from hnrn_core.policies.hnrn import WEIGHTS_DIR
    from hnrn_core.policies.numpy_actor import NumpyActor
    from hnrn_core.training.ddpg_loop import Trainer
    from hnrn_core.training.periodic_eval import make_eval_fn
    from hnrn_core.training.logs import CsvLog, plot_curves, record_manifest

    torch.set_num_threads(args.threads)
    # numpy's BLAS spinning on 2 threads next to torch on a shared 2-core machine is 20x slower.
    threadpool_limits(args.threads)
    out = None if (args.out or "none").lower() == "none" else Path(args.out)
    hmm_path = Path(args.hmm) if args.hmm else ((out / "hmm.npz") if out is not None and (out / "hmm.npz").exists() else WEIGHTS_DIR / "hmm.npz")
    cfg = train_config(args)
    hazard = HazardModel.load(hmm_path) if cfg.behaviour == "hnrn" or cfg.eval_every else None
    if not cfg.collision_penalty < 0:
        raise UserError(f"--collision-penalty must be negative, got {cfg.collision_penalty}")
    if cfg.ddpg.anchor_weight and not cfg.prior:
        raise UserError("--prior-weight needs --prior (the anchor is the imitated prior actor)")
    if (cfg.prior == "orca") != (cfg.variant == "memory") and cfg.prior:
        raise UserError("--prior orca goes with --variant memory (it distils into the memory actor's input), "
                        "the scripted priors with --variant hnrn")
    if not 0.0 <= cfg.movers <= 1.0 or not 0.0 <= cfg.noise_correlation < 1.0:
        raise UserError("--movers must be in [0, 1] and --noise-correlation in [0, 1)")
    if args.max_lead_steps is not None and not args.distributed:
        raise UserError("--max-lead-steps paces the worlds of --distributed: drop it or add --distributed")
    if args.learner_worlds and not args.distributed:
        raise UserError("--learner-worlds adds worlds to a fleet's learner: drop it or add --distributed")
    if args.select_episodes is not None and (args.select != "compare" or args.select_episodes < 1):
        raise UserError(f"--select-episodes {args.select_episodes}: give a count of 1 or more, with --select compare")
    if args.learner_worlds < 0:
        raise UserError(f"--learner-worlds must be 0 or more, got {args.learner_worlds}")
    run_dir = Path(args.run_dir)
    eval_fn = (make_eval_fn(hazard, cfg.eval_scenario, cfg.eval_episodes, variant=cfg.variant, with_additions=args.eval_additions)
               if args.eval_every else None)
    sampler = None
    if args.distributed:
        from deploy.train_distributed import fleet_sampler

        if hazard is None:
            hazard = HazardModel.load(hmm_path)
        lead = {} if args.max_lead_steps is None else {"max_lead_steps": args.max_lead_steps}
        sampler = fleet_sampler(cfg, run_dir, hmm_path, cfg.worlds, learner_worlds=args.learner_worlds, **lead)
    log = CsvLog(run_dir / "train.csv", resume=args.resume)
    trainer = Trainer(cfg, hazard, run_dir, log, eval_fn, sampler=sampler)
    if args.resume:
        if not trainer.resume():
            raise UserError(f"--resume: no checkpoint in {run_dir}: start without --resume")
        print(f"resumed from {run_dir / 'checkpoint.pt'} at update {trainer.agent.updates}", file=sys.stderr)
    with tqdm(total=cfg.updates, initial=trainer.agent.updates, desc="ddpg", unit="upd", mininterval=5.0) as bar:
        result = trainer.run(bar)
    title = {"plus": "hnrn-plus DDPG (hybrid reward, residual actor)", "memory": "HNRN DDPG (memory actor, fused loop)",
             "hnrn": "HNRN DDPG (collision-only reward)"}[cfg.variant]
    plot_curves(run_dir / "train.csv", run_dir / "train.png",
                f"{title}, seed {cfg.seed}" + (f", {cfg.worlds} world services" if args.distributed else ""))
    choice = choose_exported_actor(args, cfg, run_dir, hmm_path)
    src = run_dir / choice.chosen
    suffix = {"plus": "_plus", "memory": "", "hnrn": "_paper"}[cfg.variant]
    actor_name, ckpt_name = f"actor{suffix}.npz", f"ddpg{suffix}.pt"
    command, resumed_by = trainer.provenance()
    weights = run_dir / "weights"
    for where in [weights] + ([out] if out is not None and Path(out).resolve() != weights.resolve() else []):
        where.mkdir(parents=True, exist_ok=True)
        NumpyActor.from_npz(src).save_npz(where / actor_name)
        trainer.agent.save(where / ckpt_name, {"note": f"final DDPG state (float16); {actor_name} is {src.name}"}, half=True)
        if where == weights and Path(hmm_path).resolve() != (where / "hmm.npz").resolve():
            shutil.copy(hmm_path, where / "hmm.npz")
        record_manifest(where, [actor_name, ckpt_name], cfg.seed, result["wall_s"],
                        {"updates": result["updates"], "transitions": result["transitions"], "selected": src.name,
                         "selection": choice.record(),
                         "best_eval": list(result["best"]), **({"prior_fit": result["prior_fit"]} if "prior_fit" in result else {}),
                         "train_config": asdict(cfg), **resumed_by}, command=command)
        print(f"wrote {where / actor_name} (from {src.name}) and {where / ckpt_name}", file=sys.stderr if args.json else sys.stdout)
    summary = {k: (list(v) if isinstance(v, tuple) else v) for k, v in result.items()}
    summary.update({"sampler": "fleet" if args.distributed else "in-process", "run_dir": str(run_dir),
                    "weights_dir": str(weights), "actor": str(weights / actor_name), "selected": src.name,
                    "selection": choice.record()})
    print(json.dumps(summary, default=str))
    return 0
