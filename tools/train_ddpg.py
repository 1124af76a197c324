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
from pathlib import Path


def add_arguments(p) -> None:
    from hnrn_core.policies.scripted import AVOIDANCES
    from hnrn_core.training.ddpg_loop import TrainConfig

    d = TrainConfig()
    p.add_argument("--regime", choices=["collision-only", "hybrid", "two-stage"], default="collision-only",
                   help="collision-only: the reward inside HNRN (default); hybrid / two-stage: the Fig 4 comparisons")
    p.add_argument("--seed", type=int, default=d.seed, help="seed of everything (default: %(default)s)")
    p.add_argument("--updates", type=int, default=d.updates, help="gradient steps (default: %(default)s)")
    p.add_argument("--max-wall-s", "--duration", dest="max_wall_s", type=float, default=d.max_wall_s,
                   help="wall-time budget in s (default: %(default)s)")
    p.add_argument("--worlds", type=int, default=d.worlds,
                   help="worlds stepped side by side; with --distributed, world services (default: %(default)s)")
    p.add_argument("--distributed", action="store_true",
                   help="the same training with its experience from agent processes over Zenoh (one per robot), fed by "
                        "--worlds world services in lockstep (world j runs the j-th scenario of --scenarios); this "
                        "process is their learner and publishes an actor to them only when it beats theirs on the "
                        "periodic evaluation")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON line (it names the weights directory)")
    p.add_argument("--episode-steps", type=int, default=d.episode_steps, help="training episode cap (Table 1: 30)")
    p.add_argument("--world-steps", type=int, default=d.world_steps,
                   help="steps a world lives before a new layout (default %(default)s = fresh layout per episode)")
    p.add_argument("--scenarios", default=",".join(d.scenario_mix),
                   help="scenario mix: registry names, ring-N, crossing-N, dense-N (default: %(default)s)")
    p.add_argument("--behaviour", choices=["hnrn", "actor"], default=d.behaviour,
                   help="roll-outs with the fused HNRN policy (default) or the actor alone")
    p.add_argument("--variant", choices=["hnrn", "memory", "plus"], default=d.variant,
                   help="hnrn: the paper's scan-only actor (collision-only reward; exports actor_paper.npz, ddpg_paper.pt, "
                        "which hnrn-paper and ddpg run); memory: the shipped hnrn actor (scan history, target command, "
                        "velocity and lambda_s in; progress + arrival + collision reward, inside the deployed fused loop; "
                        "exports actor.npz, ddpg.pt); plus: the hnrn-plus residual actor (exports actor_plus.npz, ddpg_plus.pt)")
    p.add_argument("--movers", type=float, default=d.movers,
                   help="fraction of training robots driven by the target controller alone, never yielding (default: %(default)s)")
    p.add_argument("--reward-range-m", type=float, default=d.reward_range_m,
                   help="eq-5 coverage of the reward on the scan clipped at this range, m (default: %(default)s; 0 = the full range)")
    p.add_argument("--collision-penalty", type=float, default=d.collision_penalty,
                   help="reward of a collision step, < 0 (default: %(default)s)")
    p.add_argument("--collision-bootstrap", action="store_true",
                   help="a collision ends the robot's episode but is not terminal for the value (see TrainConfig.collision_terminal)")
    p.add_argument("--eval-scenarios", default=d.eval_scenario,
                   help="periodic evaluation (and best-actor choice): comma-separated scenarios, --eval-episodes of each (default: %(default)s)")
    p.add_argument("--scan-only-critic", action="store_true",
                   help="variant hnrn: the critic sees the scan only, like the actor (default: it also sees the target command and velocity)")
    p.add_argument("--prior", choices=["none", "orca", *AVOIDANCES], default=d.prior or "none",
                   help="start the actor before DDPG: orca = DAgger of orca-tuned's crossings into the actor's part of eq 9 "
                        "(variant memory; hnrn_core/training/distill.py), or imitate a scripted avoidance "
                        "(hnrn_core/policies/scripted.py); default: none, a random actor")
    p.add_argument("--prior-episodes", type=int, default=d.prior_episodes,
                   help="roll-outs the imitation learns from (orca: per DAgger round; default: %(default)s)")
    p.add_argument("--prior-rounds", type=int, default=d.prior_rounds,
                   help="--prior orca: DAgger rounds, the first driven by ORCA alone (default: %(default)s)")
    p.add_argument("--prior-updates", type=int, default=d.prior_updates,
                   help="regression steps of the imitation (orca: after each DAgger round; default: %(default)s)")
    p.add_argument("--prior-weight", type=float, default=d.ddpg.anchor_weight,
                   help="weight of the squared distance to the imitated prior actor in the actor loss (TD3+BC style; default: %(default)s)")
    p.add_argument("--critic-warmup", type=int, default=d.critic_warmup,
                   help="the first N DDPG updates train the critic only (default: %(default)s)")
    p.add_argument("--noise", type=float, default=d.noise, help="initial exploration noise std (default: %(default)s)")
    p.add_argument("--noise-correlation", type=float, default=d.noise_correlation,
                   help="AR(1) step-to-step correlation of the exploration noise, 0 = white (default: %(default)s)")
    p.add_argument("--noise-final", type=float, default=d.noise_final, help="final exploration noise std (default: %(default)s)")
    p.add_argument("--learning-starts", type=int, default=d.learning_starts, help="transitions before updating")
    p.add_argument("--updates-per-step", type=int, default=d.updates_per_step, help="gradient steps per world step")
    p.add_argument("--actor-lr", type=float, default=d.ddpg.actor_lr, help="Table 1: 1e-4")
    p.add_argument("--critic-lr", type=float, default=d.ddpg.critic_lr, help="Table 1: 1e-5")
    p.add_argument("--tau", type=float, default=d.ddpg.tau, help="soft update (Table 1's swapped gamma): 0.001")
    p.add_argument("--gamma", type=float, default=d.ddpg.gamma, help="discount (Table 1's swapped tau): 0.99")
    p.add_argument("--action-l2", type=float, default=d.ddpg.action_l2, help="weight of mean(a^2) in the actor loss (default: %(default)s)")
    p.add_argument("--hidden", default=",".join(map(str, d.ddpg.hidden)), help="hidden layer sizes (default: %(default)s)")
    p.add_argument("--eval-every", type=int, default=d.eval_every, help="updates between HNRN evaluations on random-20")
    p.add_argument("--eval-episodes", type=int, default=d.eval_episodes, help="episodes per periodic evaluation")
    p.add_argument("--eval-additions", action="store_true",
                   help="evaluate (and choose the best actor) with the deployed policy's additions: stall recovery, speed guard, "
                        "lambda_s cap (default: the paper's bare hierarchy)")
    p.add_argument("--checkpoint-every", type=int, default=d.checkpoint_every, help="updates between checkpoints")
    p.add_argument("--select", choices=["best", "final"], default="best",
                   help="which actor to export: best periodic evaluation (default) or the last")
    p.add_argument("--run-dir", default="runs/ddpg", help="checkpoint, CSV and PNG go here (default: %(default)s)")
    p.add_argument("--resume", action="store_true", help="continue from RUN_DIR/checkpoint.pt")
    p.add_argument("--out", default=None,
                   help="also export to this weights directory, e.g. hnrn_core/weights to replace the shipped actor "
                        "(default: none; RUN_DIR/weights is always written)")
    p.add_argument("--hmm", default=None, help="hazard model for the behaviour policy (default: OUT/hmm.npz, else the shipped one)")
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1: the machine is shared)")


def run(args) -> int:
    from hnrn_core.errors import UserError

    if args.regime != "collision-only":
        try:
            from hnrn_core.training.regimes import train_regime
        except ModuleNotFoundError as exc:
            raise UserError(f"regime {args.regime!r} needs hnrn_core.training.regimes, not in this build ({exc.name} missing)") from exc
        return int(train_regime(args) or 0)

    import torch
    from threadpoolctl import threadpool_limits
    from tqdm import tqdm

    from hnrn_core.policies.hazard import HazardModel
    from hnrn_core.policies.hnrn import WEIGHTS_DIR
    from hnrn_core.policies.numpy_actor import NumpyActor
    from hnrn_core.training.ddpg_loop import Trainer, TrainConfig
    from hnrn_core.training.periodic_eval import make_eval_fn
    from hnrn_core.training.training_scenarios import parse_eval_scenarios, parse_scenario_mix
    from hnrn_core.training.ddpg import DDPGConfig
    from hnrn_core.training.logs import CsvLog, plot_curves, record_manifest

    torch.set_num_threads(args.threads)
    # numpy's BLAS spinning on 2 threads next to torch on a shared 2-core machine is 20x slower.
    threadpool_limits(args.threads)
    out = None if (args.out or "none").lower() == "none" else Path(args.out)
    hmm_path = Path(args.hmm) if args.hmm else ((out / "hmm.npz") if out is not None and (out / "hmm.npz").exists() else WEIGHTS_DIR / "hmm.npz")
    hazard = HazardModel.load(hmm_path) if args.behaviour == "hnrn" or args.eval_every else None
    mix = parse_scenario_mix(args.scenarios)
    if not args.collision_penalty < 0:
        raise UserError(f"--collision-penalty must be negative, got {args.collision_penalty}")
    prior = "" if args.prior == "none" else args.prior
    if args.prior_weight and not prior:
        raise UserError("--prior-weight needs --prior (the anchor is the imitated prior actor)")
    if (prior == "orca") != (args.variant == "memory") and prior:
        raise UserError("--prior orca goes with --variant memory (it distils into the memory actor's input), "
                        "the scripted priors with --variant hnrn")
    if not 0.0 <= args.movers <= 1.0 or not 0.0 <= args.noise_correlation < 1.0:
        raise UserError("--movers must be in [0, 1] and --noise-correlation in [0, 1)")
    hidden = tuple(int(h) for h in args.hidden.split(","))
    cfg = TrainConfig(seed=args.seed, updates=args.updates, max_wall_s=args.max_wall_s, worlds=args.worlds,
                      episode_steps=args.episode_steps, world_steps=args.world_steps, scenario_mix=mix, behaviour=args.behaviour, variant=args.variant, noise=args.noise,
                      movers=args.movers, collision_penalty=args.collision_penalty, collision_terminal=not args.collision_bootstrap,
                      eval_scenario=parse_eval_scenarios(args.eval_scenarios), noise_correlation=args.noise_correlation, critic_sees_target=not args.scan_only_critic,
                      reward_range_m=None if not args.reward_range_m else float(args.reward_range_m),
                      noise_final=args.noise_final, prior=prior, prior_episodes=args.prior_episodes, prior_rounds=args.prior_rounds,
                      prior_updates=args.prior_updates, critic_warmup=args.critic_warmup, learning_starts=args.learning_starts,
                      updates_per_step=args.updates_per_step, eval_every=args.eval_every,
                      eval_episodes=args.eval_episodes, checkpoint_every=args.checkpoint_every,
                      ddpg=DDPGConfig(actor_lr=args.actor_lr, critic_lr=args.critic_lr, tau=args.tau, gamma=args.gamma, hidden=hidden,
                                      action_l2=args.action_l2, anchor_weight=args.prior_weight))
    run_dir = Path(args.run_dir)
    eval_fn = (make_eval_fn(hazard, cfg.eval_scenario, cfg.eval_episodes, variant=cfg.variant, with_additions=args.eval_additions)
               if args.eval_every else None)
    sampler = None
    if args.distributed:
        from deploy.train_distributed import fleet_sampler

        if hazard is None:
            hazard = HazardModel.load(hmm_path)
        sampler = fleet_sampler(cfg, run_dir, hmm_path, cfg.worlds)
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
    src = run_dir / ("actor_best.npz" if args.select == "best" and (run_dir / "actor_best.npz").exists() else "actor_final.npz")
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
                         "best_eval": list(result["best"]), **({"prior_fit": result["prior_fit"]} if "prior_fit" in result else {}),
                         **resumed_by}, command=command)
        print(f"wrote {where / actor_name} (from {src.name}) and {where / ckpt_name}", file=sys.stderr if args.json else sys.stdout)
    summary = {k: (list(v) if isinstance(v, tuple) else v) for k, v in result.items()}
    summary.update({"sampler": "fleet" if args.distributed else "in-process", "run_dir": str(run_dir),
                    "weights_dir": str(weights), "actor": str(weights / actor_name), "selected": src.name})
    print(json.dumps(summary, default=str))
    return 0
