"""How the PaperController gains were tuned: a coordinate search on one batched rollout each.

    python -m baselines.tune            # the search from the frozen defaults (about 2 minutes)
    python -m baselines.tune --report   # only evaluate the defaults

Each candidate runs the standard set (40 shifts, nominal parameters) and a randomized
tuning set (the 40 standard shifts twice under domain randomization, env seed 2024: not the
shipped ``robust`` evaluation suite, nor the tests' seed 12345) as batches. The score to
minimise is

    mean peak jerk (standard) + 0.5 mean peak jerk (randomized) + 0.5 mean normalized
    friction work (standard) + 2 mean shift duration in s (standard)
    + 0.01 mean torque hole in N m (standard)

plus a penalty of 100 for each violated hard requirement: a failed shift (either set), a
standard shift above 10 m/s^3, and the paper cases (peak jerk < 5 m/s^3, duration <= 1.0 s,
1-2 normalized friction work <= 1.5). Where the default sits on the jerk-versus-work front is
set by these weights; ``time_scale`` moves along the front. The search sweeps one gain at a time over a few
multiples of its current value, keeps the best, and repeats for ``--rounds`` rounds.
Nothing is tuned on truth the controller could not see at run time: the rollouts only
score it. The frozen defaults in ``PaperGains`` are the result (see baselines/README.md).
"""

from __future__ import annotations

import argparse
import time

from baselines.paper_controller import PaperController, PaperGains
from ddct_gym.rollout import rollout
from ddct_gym.scenarios import scenario_dicts

TUNING_SEED = 2024
PAPER = [dict(shift="1-2", pedal=0.3, speed_kmh=17.51), dict(shift="2-1", pedal=0.3, speed_kmh=7.069)]
# gains searched and the factors tried around the current value
SEARCH = {
    "kp": (0.5, 0.75, 1.5, 2.0), "ki": (0.0, 0.5, 2.0), "jerk_budget": (0.75, 1.25, 1.5),
    "hold": (0.6, 0.8), "hold_off": (0.6, 0.8), "t_ipn_off": (0.7, 1.3),
    "land_rate": (0.5, 2.0), "t_land": (0.75, 1.5), "t_tp": (0.75, 1.33),
    "t_ipn": (0.8, 1.2), "t_ipo": (0.8, 1.2), "t_hb": (0.75, 1.5), "t_tpl": (0.75, 1.5),
    "prefill": (0.5, 2.0), "mu_gain": (0.0, 0.5, 2.0), "margin_hi": (0.5, 2.0), "ramp_out": (0.5, 1.5),
}


def evaluate(gains: PaperGains, robust: bool = True) -> dict[str, float]:
    std = rollout(PaperController(gains=gains), scenario_dicts()).metrics
    pap = rollout(PaperController(gains=gains), PAPER).metrics
    out = {
        "std_jerk": float(std["peak_jerk"].mean()), "std_max": float(std["peak_jerk"].max()),
        "std_work": float(std["friction_work_norm"].mean()), "std_fail": float((~std["success"]).sum()),
        "std_dur": float(std["shift_duration"].mean()), "std_hole": float(std["torque_hole"].mean()),
        "paper_jerk": float(pap["peak_jerk"].max()), "paper_dur": float(pap["shift_duration"].max()),
        "paper_w12": float(pap["friction_work_norm"][0]), "paper_fail": float((~pap["success"]).sum()),
    }
    if robust:
        seeded = [{**s, "seed": TUNING_SEED + i} for i, s in enumerate(scenario_dicts() * 2)]
        rob = rollout(PaperController(gains=gains), seeded, env_kwargs={"randomize": True}).metrics
        out.update(rob_jerk=float(rob["peak_jerk"].mean()), rob_max=float(rob["peak_jerk"].max()),
                   rob_fail=float((~rob["success"]).sum()))
    return out


def score(m: dict[str, float]) -> float:
    s = m["std_jerk"] + 0.5 * m.get("rob_jerk", 0.0) + 0.5 * m["std_work"] + 2.0 * m["std_dur"] + 0.01 * m["std_hole"]
    penalty = m["std_fail"] + m.get("rob_fail", 0.0) + m["paper_fail"] + (m["std_max"] > 10) + \
        (m["paper_jerk"] >= 5) + (m["paper_dur"] > 1.0) + (m["paper_w12"] > 1.5)
    return s + 100.0 * penalty


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--report", action="store_true", help="only evaluate the frozen defaults")
    args = ap.parse_args()
    best = PaperGains()
    t0 = time.time()
    m = evaluate(best)
    best_score = score(m)
    print(f"defaults: score {best_score:.3f}  " + "  ".join(f"{k} {v:.3g}" for k, v in m.items()))
    if args.report:
        return
    for rnd in range(args.rounds):
        for name, factors in SEARCH.items():
            base = getattr(best, name)
            for f in factors:
                cand = best.replace(**{name: float(base * f)})
                m = evaluate(cand)
                s = score(m)
                mark = ""
                if s < best_score - 1e-3:
                    best, best_score, mark = cand, s, "  <- best"
                print(f"round {rnd} {name}={base * f:.4g}: score {s:.3f}{mark}", flush=True)
    print(f"\nbest score {best_score:.3f} after {time.time() - t0:.0f} s; gains differing from the defaults:")
    default = PaperGains()
    for k in vars(default):  # a gain the search kept is the default's own value
        if getattr(best, k) != getattr(default, k):
            print(f"  {k}: {getattr(default, k)} -> {getattr(best, k)}")


if __name__ == "__main__":
    main()
