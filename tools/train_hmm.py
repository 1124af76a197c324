"""`hnrn train hmm`: collect laser sequences from roll-outs, fit the 10-state Gaussian HMM,
rank its states, write hmm.npz (+ MANIFEST entry) to the run's weights folder."""

from __future__ import annotations

import time
from pathlib import Path

DEFAULT_SCENARIOS = "random-8,random-20,random-32,circle-8,circle-16,obstacles-12"
DEFAULT_OUT = "runs/hmm/weights"
"""A run folder: a training run never overwrites the shipped weights unless told to."""


def add_arguments(p) -> None:
    p.add_argument("--scenarios", default=DEFAULT_SCENARIOS, help="comma-separated scenarios to roll out (default: %(default)s)")
    p.add_argument("--episodes", type=int, default=6, help="episodes per scenario (default: %(default)s)")
    p.add_argument("--max-steps", type=int, default=300, help="step cap per collection episode (default: %(default)s)")
    p.add_argument("--noise", type=float, default=0.3, help="std of the noise added to the target controller (default: %(default)s)")
    p.add_argument("--states", type=int, default=10, help="HMM hidden states (the paper's 10; default: %(default)s)")
    p.add_argument("--n-iter", type=int, default=50, help="Baum-Welch iterations (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="seed of roll-outs and HMM init (default: %(default)s)")
    p.add_argument("--range-m", type=float, default=None,
                   help="clip the scans the HMM sees at this range, in m (default: 1.0, see hazard.HAZARD_RANGE_M); "
                        "0 = the laser's full range")
    p.add_argument("--out", default=DEFAULT_OUT, help="weights directory (default: %(default)s; the shipped weights in "
                                                 "hnrn_core/weights change only when named here)")


def run(args) -> int:
    from tqdm import tqdm

    from hnrn_core.errors import UserError
    from hnrn_core.policies.hazard import HAZARD_BEAMS, HAZARD_RANGE_M
    from hnrn_core.scenarios import make_scenario
    from hnrn_core.training.collect import NoisyTargetPolicy, collect_sequences
    from hnrn_core.training.hmm_fit import fit_gaussian_hmm, rank_states, to_hazard_model
    from hnrn_core.training.logs import record_manifest

    t0 = time.time()
    range_m = HAZARD_RANGE_M if args.range_m is None else (None if args.range_m == 0 else float(args.range_m))
    if range_m is not None and not range_m > 0:
        raise UserError(f"--range-m must be > 0 (or 0 for the full range), got {args.range_m}")
    scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    for s in scenarios:
        make_scenario(s, 0)  # fail early on a bad name
    out = Path(args.out or DEFAULT_OUT)
    out.mkdir(parents=True, exist_ok=True)
    with tqdm(total=len(scenarios) * args.episodes, desc="collect scans", unit="ep") as bar:
        data = collect_sequences(scenarios, args.episodes, args.seed, NoisyTargetPolicy(args.noise), args.max_steps, bar,
                                  range_m=range_m)
    print(f"collected {data.features.shape[0]} scans in {len(data.lengths)} sequences")
    t1 = time.time()
    model = fit_gaussian_hmm(data.features, data.lengths, args.states, args.seed, args.n_iter)
    rank, reward = rank_states(model, data.features, data.lengths, data.coverage)
    version = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    hm = to_hazard_model(model, rank, reward, HAZARD_BEAMS, version, range_m)
    hm.save(out / "hmm.npz")
    wall = time.time() - t0
    print(f"fitted in {time.time() - t1:.1f} s ({model.monitor_.iter} iterations, converged={model.monitor_.converged})")
    for s in sorted(range(hm.n_states), key=lambda s: hm.rank[s]):
        print(f"  rank {hm.rank[s]:2d}  state {s}  mean eq-5 reward {hm.state_reward[s]:+.3f}")
    record_manifest(out, ["hmm.npz"], args.seed, wall, {"scans": int(data.features.shape[0]), "version": version,
                                                          "range_m": range_m})
    print(f"wrote {out / 'hmm.npz'} ({wall:.1f} s)")
    return 0
