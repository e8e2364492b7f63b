"""Speed of DDCTShift-v0: native vector env, single env, SyncVectorEnv.

Prints env steps per second and the cost of the env layer (action mapping, observation,
reward, termination, info, autoreset) on top of the bare physics step it wraps. Actions are
uniformly random by default; ``--policy paper`` drives every env with the paper controller
instead (its own time is not counted), the clutch-event rate of real shifts.

Each size also gets a limit measured in the same run: the arithmetic a step cannot avoid,
one dense (13 x 12) @ (12) product per vehicle as one batched matmul and the check of its
four event functions, and the step's time as a multiple of it. Beside the physics time is
the part of it spent on clutch events (locating them, changing modes, and the substeps a
vehicle runs again after one), since that part grows with the event rate. The memory per sub-env is
the bytes of every array the env and its driveline hold (state, cached matrices and work
arrays; shared ones counted once) over the number of sub-envs. The last two columns are the
event resolutions per step (one per pass that met an event: the vehicles that met one are
resolved together, whatever their substep) and the time of one: its fixed cost of a few hundred
numpy calls shows at small N.

    python benchmarks/bench_env.py [--sizes 1 64 1024 4096] [--steps 200] [--policy paper] [--reference]
                                   [--randomize default|wide] [--sync-sizes 64 1024 | --sync-sizes]
                                   [--repeats 1]

``--repeats R`` measures every row R times and keeps the fastest (with the figures of that
run): on a machine shared with other jobs, single runs can differ by a third.

``--randomize`` draws every episode's car as training does (``robust``'s ranges, or ``wide``);
then every autoreset computes the step matrices of a new parameter set, and the ``resets us``
column (the autoresets' part of the step) shows what that costs.

``--ratios`` prints only the rates on randomized cars (``default`` and ``wide``) over the rate
on nominal cars, the three envs stepped in turn in one process (one step each, so they share
the machine's load):

    python benchmarks/bench_env.py --ratios --sizes 4096 --policy paper [--steps 200] [--repeats 3]

``--reference`` runs the driveline's per-vehicle reference products instead of the grouped
ones, for an A/B comparison under the same machine load.

``--thermal`` instead times the env with the clutch thermal network off and on (its fade, the
temperature estimates and their observation entries), paired in one process under the paper
controller: the two envs take turns in blocks of steps (``benchmarks/thermal.py``'s ``paired``),
at each of ``--sizes``, ``--steps`` per turn round, the fastest of ``--repeats``.

``--shield`` times the env with the safety shield off and on the same way (paired, in one
process, under the paper controller: the shield checks every step and acts on none);
``--block`` sets the steps per turn (default 50; 10 pairs the turns closer on a loaded machine):

    python benchmarks/bench_env.py --shield --sizes 4096 --steps 200 --repeats 5 --block 10

``--workers 1 2`` times the sharded vector env (``workers=K``) for each K in turns, in one run,
and prints each rate over the first K's; ``--costs`` adds the per-step costs that bound the
scaling and an estimate up to 16 workers (``benchmarks/sharding.py``):

    python benchmarks/bench_env.py --workers 1 2 --sizes 4096 --steps 200 --repeats 3 --block 10 [--costs]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Sequence

import gymnasium as gym
import numpy as np

import ddct_gym  # noqa: F401  (registers DDCTShift-v0)
from ddct_gym.env import DDCTShiftEnv, DDCTShiftVectorEnv


class Actions:
    """Per-step actions for n envs: pre-drawn random ones, or the paper controller's."""

    def __init__(self, n: int, steps: int, policy: str, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)  # uniform: episodes end by success and by failure, autoresets run
        self.random = rng.uniform(-1, 1, size=(steps, n, 3)).astype(np.float32) if policy == "random" else None
        self.controller = None
        if policy == "paper":
            from baselines import PaperController

            self.controller = PaperController()

    def __call__(self, k: int, obs: np.ndarray) -> np.ndarray:
        if self.controller is None:
            return self.random[k] if obs.ndim == 2 else self.random[k, 0]
        return self.controller.predict(obs)[0]


class Clock:
    """Accumulates the time spent in ``owner.name``, which it wraps in place: the physics step
    proper (a driveline's ``_advance``) or the autoresets (``ShiftCore.reset``)."""

    def __init__(self, owner: object, name: str) -> None:
        self.seconds = 0.0
        method = getattr(owner, name)

        def timed(*args: object) -> object:
            t0 = time.perf_counter()
            try:
                return method(*args)
            finally:
                self.seconds += time.perf_counter() - t0

        setattr(owner, name, timed)


class EventClock:
    """Accumulates the time the grouped physics step spends on clutch events: the event
    resolution, the mode changes of clutches that unlock at a step's start, and the passes
    that continue vehicles after an event (their plans and substeps). Counted only within
    the physics step (a reset's plan is not an event's), calls nested in one another once."""

    def __init__(self, driveline: object) -> None:
        self.seconds = 0.0
        self.resolutions = 0  # calls of the event resolution, and their seconds
        self.resolution_seconds = 0.0
        self._depth = 0
        self._stepping = False
        for name in ("_resolve_events", "_transition", "_build_plan"):
            self._wrap(driveline, name)
        advance = driveline._advance

        def flagged_advance() -> None:
            self._stepping = True
            try:
                advance()
            finally:
                self._stepping = False

        driveline._advance = flagged_advance
        run_pass = driveline._pass

        def timed_pass(plan: object, start: object, log: object) -> object:
            # A pass with a start column per vehicle continues vehicles after an event.
            if start is None:
                return run_pass(plan, start, log)
            return self._timed(run_pass, plan, start, log)

        driveline._pass = timed_pass

    def _wrap(self, driveline: object, name: str) -> None:
        method = getattr(driveline, name)
        if name == "_build_plan":
            def timed(ids: object) -> object:  # the plan of all vehicles is the step's own
                return method(ids) if ids is None else self._timed(method, ids)
        elif name == "_resolve_events":
            def timed(*args: object) -> object:
                t0 = time.perf_counter()
                try:
                    return self._timed(method, *args)
                finally:
                    if self._stepping:
                        self.resolutions += 1
                        self.resolution_seconds += time.perf_counter() - t0
        else:
            def timed(*args: object) -> object:
                return self._timed(method, *args)
        setattr(driveline, name, timed)

    def _timed(self, method: object, *args: object) -> object:
        if not self._stepping:
            return method(*args)
        self._depth += 1
        t0 = time.perf_counter()
        try:
            return method(*args)
        finally:
            self._depth -= 1
            if self._depth == 0:
                self.seconds += time.perf_counter() - t0


def time_vector(n: int, steps: int, mode: str, policy: str, randomize: bool | str = False
                ) -> tuple[float, float, float, float, int, float, float]:
    """Seconds per vector step, of its physics, of the physics' event part and of its
    autoresets; bytes per sub-env; event resolutions per step and seconds per resolution."""
    env = DDCTShiftVectorEnv(num_envs=n, action_mode=mode, randomize=randomize)
    obs, _ = env.reset(seed=0)
    actions = Actions(n, steps, policy)
    clock = Clock(env.core.driveline, "_advance")
    events = EventClock(env.core.driveline)
    resets = Clock(env.core, "reset")
    obs = env.step(actions(0, obs))[0]
    clock.seconds = events.seconds = resets.seconds = events.resolution_seconds = total = 0.0
    events.resolutions = 0
    for k in range(1, steps):
        action = actions(k, obs)
        start = time.perf_counter()
        obs = env.step(action)[0]
        total += time.perf_counter() - start
    memory = array_bytes(env.core) // n
    per_step = steps - 1
    return (total / per_step, clock.seconds / per_step, events.seconds / per_step, resets.seconds / per_step, memory,
            events.resolutions / per_step, events.resolution_seconds / max(events.resolutions, 1))


def paired_rates(n: int, steps: int, mode: str, policy: str, cars: Sequence[str]) -> dict[str, float]:
    """Env-steps/s of one vector env per kind of car (``off``: nominal; or a randomization),
    stepped in turn, one step each, so that every env sees the same machine load."""
    envs = {car: DDCTShiftVectorEnv(num_envs=n, action_mode=mode, randomize=False if car == "off" else car)
            for car in cars}
    obs = {car: env.reset(seed=0)[0] for car, env in envs.items()}
    actions = {car: Actions(n, steps + 1, policy) for car in cars}
    seconds = dict.fromkeys(cars, 0.0)
    for k in range(steps + 1):
        for car, env in envs.items():
            action = actions[car](k, obs[car])
            start = time.perf_counter()
            obs[car] = env.step(action)[0]
            if k:  # the first step builds the plans
                seconds[car] += time.perf_counter() - start
    return {car: n * steps / seconds[car] for car in cars}


def time_single(steps: int, mode: str, policy: str, randomize: bool | str = False) -> tuple[float, float]:
    env = DDCTShiftEnv(action_mode=mode, randomize=randomize)
    obs, _ = env.reset(seed=0)
    actions = Actions(1, steps, policy)
    clock = Clock(env.core.driveline, "_advance")
    total = 0.0
    for k in range(steps):
        action = actions(k, obs)
        start = time.perf_counter()
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            obs, _ = env.reset()
        total += time.perf_counter() - start
    return total / steps, clock.seconds / steps


def time_sync(n: int, steps: int, mode: str, policy: str) -> float:
    env = gym.vector.SyncVectorEnv([lambda: gym.make("DDCTShift-v0", action_mode=mode) for _ in range(n)],
                                   autoreset_mode=gym.vector.AutoresetMode.SAME_STEP)
    obs, _ = env.reset(seed=0)
    actions = Actions(n, steps, policy)
    total = 0.0
    for k in range(steps):
        action = actions(k, obs)
        start = time.perf_counter()
        obs = env.step(action)[0]
        total += time.perf_counter() - start
    return total / steps


def limit_time(n: int, repeats: int = 200) -> float:
    """Seconds of one batched per-vehicle (13 x 12) @ (12) product and its event check."""
    rng = np.random.default_rng(0)
    v, m, y = rng.normal(size=(n, 1, 13)), rng.normal(size=(n, 13, 12)), np.empty((n, 1, 12))
    best = np.inf
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(repeats):
            np.matmul(v, m, out=y)
            bool(np.minimum.reduce(y[:, 0, 8:], axis=None) < 0.0)
        best = min(best, (time.perf_counter() - start) / repeats)
    return best


def array_bytes(*roots: object) -> int:
    """Bytes of the distinct NumPy buffers reachable from ``roots`` through attributes,
    dicts, lists and tuples."""
    seen_objects, seen_buffers, total = set(), set(), 0
    stack = list(roots)
    while stack:
        obj = stack.pop()
        if id(obj) in seen_objects:
            continue
        seen_objects.add(id(obj))
        if isinstance(obj, np.ndarray):
            base = obj
            while isinstance(base.base, np.ndarray):
                base = base.base
            if id(base) not in seen_buffers:
                seen_buffers.add(id(base))
                total += base.nbytes
        elif isinstance(obj, dict):
            stack.extend(obj.values())
        elif isinstance(obj, (list, tuple)):
            stack.extend(obj)
        elif hasattr(obj, "__dict__") or hasattr(obj, "__slots__"):
            attrs = getattr(obj, "__dict__", {})
            stack.extend(attrs.values())
            for name in getattr(type(obj), "__slots__", ()):
                if hasattr(obj, name):
                    stack.append(getattr(obj, name))
    return total


def clutch_events(mode: str, policy: str, n: int = 256, steps: int = 50) -> tuple[float, float]:
    """Lock, unlock and reversal events per env-step, and the share of env-steps that meet one."""
    env = DDCTShiftVectorEnv(num_envs=n, action_mode=mode)
    obs, _ = env.reset(seed=0)
    log = env.core.driveline.events
    env.core.driveline.record = True
    actions = Actions(n, steps, policy, seed=1)
    with_event = 0
    for k in range(steps):
        before = len(log)
        obs = env.step(actions(k, obs))[0]
        with_event += len({vehicle for _, vehicle, _ in log[before:]})
    return len(log) / (n * steps), with_event / (n * steps)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 4096])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--sync-sizes", type=int, nargs="*", default=[64, 1024])
    parser.add_argument("--action-mode", default="absolute", choices=("absolute", "delta"))
    parser.add_argument("--policy", default="random", choices=("random", "paper"))
    parser.add_argument("--reference", action="store_true", help="per-vehicle reference products in the driveline")
    parser.add_argument("--repeats", type=int, default=1, help="measure each row this many times, keep the fastest")
    parser.add_argument("--randomize", default="off", choices=("off", "default", "wide"),
                        help="each episode's car drawn from robust's ranges (default) or the wide ones")
    parser.add_argument("--ratios", action="store_true",
                        help="only the randomized cars' rates over the nominal cars', stepped in turn in one process")
    parser.add_argument("--thermal", action="store_true", help="paired A/B: the thermal network off and on")
    parser.add_argument("--shield", action="store_true", help="paired A/B: the safety shield off and on")
    parser.add_argument("--block", type=int, default=50,
                        help="(--shield) steps per turn of the paired A/B: shorter turns share the load closer")
    parser.add_argument("--workers", type=int, nargs="+",
                        help="time the sharded vector env with each of these worker counts, in turns")
    parser.add_argument("--costs", action="store_true",
                        help="(--workers) the per-step costs of sharding and the estimate to 16 workers")
    parser.add_argument("--independent", action="store_true",
                        help="(--workers) K independent processes of N/K envs at once: the ceiling of sharding")
    args = parser.parse_args()
    if args.workers:
        if min(args.workers) < 1 or args.block < 1 or args.repeats < 1:
            parser.error("--workers, --block and --repeats must be >= 1")
        from sharding import costs, independent, speed  # benchmarks/sharding.py, beside this script

        sizes = [4096] if args.sizes == parser.get_default("sizes") else args.sizes
        if args.independent:
            independent(sizes, args.workers, args.steps, args.repeats)
            return
        speed(sizes, args.workers, args.steps, args.repeats, args.block)
        if args.costs:
            costs(sizes, args.steps, args.repeats, args.block)
        return
    if args.ratios:
        print_ratios(args)
        return
    if args.thermal:
        from thermal import speed  # benchmarks/thermal.py, beside this script

        speed(args.sizes, args.steps, args.repeats)
        return
    if args.shield:
        from thermal import paired  # benchmarks/thermal.py, beside this script

        print("env steps/s under the paper controller, shield off / on (fastest of each, paired):")
        for n in args.sizes:
            off, on = paired(lambda on, n=n: DDCTShiftVectorEnv(n, shield=on), args.steps, args.repeats, args.block)
            print(f"  vector N={n:<6d} {off:10.0f} {on:10.0f}   cost {100 * (off / on - 1):+.1f} % of a step")
        return
    if args.reference:
        import functools

        import ddct_gym.env

        ddct_gym.env.Driveline = functools.partial(ddct_gym.env.Driveline, reference=True)
    if args.policy == "paper" and args.action_mode != "absolute":
        parser.error("the paper controller acts in absolute mode")
    randomize = False if args.randomize == "off" else args.randomize
    events, share = clutch_events(args.action_mode, args.policy)
    products = "per-vehicle reference" if args.reference else "grouped"
    print(f"{args.policy} actions, action_mode={args.action_mode}, {products} products, cars: {args.randomize}: "
          f"{events:.3f} clutch events per env-step (nominal cars), {100 * share:.1f} % of env-steps meet one")
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    total, physics = min((time_single(args.steps * 5, args.action_mode, args.policy, randomize)
                          for _ in range(args.repeats)), key=lambda r: r[0])
    print(f"single env (gymnasium.Env, unwrapped): {total * 1e6:.1f} us/step, physics {physics * 1e6:.1f} us, "
          f"env layer +{100 * (total / physics - 1):.0f} %")
    print(f"{'N':>6} {'us/step':>10} {'env-steps/s':>13} {'physics us':>11} {'events us':>10} {'env layer':>10} "
          f"{'resets us':>10} {'limit us':>9} {'x limit':>8} {'bytes/env':>10} {'res/step':>9} {'us/res':>7}")
    native = {}
    for n in args.sizes:
        total, physics, event_part, reset_part, memory, resolutions, per_resolution = min(
            (time_vector(n, args.steps, args.action_mode, args.policy, randomize) for _ in range(args.repeats)),
            key=lambda r: r[0])
        limit = limit_time(n)
        native[n] = n / total
        layer = 100 * (total / physics - 1)
        print(f"{n:>6} {total * 1e6:>10.1f} {n / total:>13,.0f} {physics * 1e6:>11.1f} {event_part * 1e6:>10.1f} "
              f"{layer:>9.0f}% {reset_part * 1e6:>10.1f} "
              f"{limit * 1e6:>9.1f} {total / limit:>8.1f} {memory:>10,} {resolutions:>9.2f} "
              f"{per_resolution * 1e6:>7.0f}")
    for n in args.sync_sizes:
        per = time_sync(n, max(10, args.steps // 10), args.action_mode, args.policy)
        ratio = f" (native is {native[n] / (n / per):.0f}x)" if n in native else ""
        print(f"SyncVectorEnv N={n}: {n / per:,.0f} env-steps/s{ratio}")


def print_ratios(args: argparse.Namespace) -> None:
    """Per size: env-steps/s on nominal cars and on each randomization, the envs stepped in
    turn (``--repeats`` rounds, the median ratio of the rounds)."""
    cars = ("off", "default", "wide")
    print(f"{args.policy} actions, action_mode={args.action_mode}: env-steps/s, cars stepped in turn; "
          f"ratio over nominal cars (median of {args.repeats} rounds of {args.steps} steps)")
    print(f"{'N':>6} {'nominal':>10} {'default':>10} {'wide':>10} {'default/nom':>12} {'wide/nom':>9}")
    for n in args.sizes:
        rounds = [paired_rates(n, args.steps, args.action_mode, args.policy, cars) for _ in range(args.repeats)]
        rate = {car: float(np.median([r[car] for r in rounds])) for car in cars}
        ratio = {car: float(np.median([r[car] / r["off"] for r in rounds])) for car in cars}
        print(f"{n:>6} {rate['off']:>10,.0f} {rate['default']:>10,.0f} {rate['wide']:>10,.0f} "
              f"{ratio['default']:>12.2f} {ratio['wide']:>9.2f}")


if __name__ == "__main__":
    main()
