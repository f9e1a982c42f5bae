"""Where the env's step time goes, and how much of it is refilling caches after the physics.

Steps one in-process env of N envs (compiled kernels, as separate calls: EnvConfig.fused_step=False, where the
env's default runs them as one) with uniform random actions and times, inside each step,
the physics (stable PD and the substeps; the stable PD work also on its own: PyBullet's sends, or the batched
stable PD's state re-read, torques and sends) and each part after it that can run twice without changing anything:
the state read, the contact read, the action kernel and the post-physics kernel (FK, rewards, falls,
observations). Each of those parts then runs again at once on the same inputs, with warm caches. Also the resets
(the next episodes started in the envs that ended, their blocks drawn and made ready when due) and the directive
top-ups (the next frames of running episodes); "rest" is the step's time outside all of them. The two bare loops
of bench_env.py, the replay of the env's PyBullet work and the settled loop, are split the same way into their
physics and the rest (raw reads; the replay's resets too).

On this machine (2 cores, L2 2 MiB a core) a physics step of 64 humanoids leaves the env's code and data out of
the caches, so the first run of each part after it is slower than a warm one: the ratio column. The last lines
compare the physics: the settled loop's humanoids lie where they fell, the env's never lie (a fall ends the
episode), and the replay's go through the env's states.
usage: python benchmarks/bench_env_parts.py [--n 64] [--seconds 3] [--rounds 3]
example: python benchmarks/bench_env_parts.py --n 16   (~1 min)
"""

from __future__ import annotations

import argparse
import pickle
import statistics
import time
from collections import Counter
from dataclasses import replace

import torch
from bench_env import BareLoop, EnvLoop, ReplayLoop, embedded_mplus

from mhc.env.vec_env import EnvConfig, HumanoidVecEnv
from mhc.episodes import EpisodeSampler
from mhc.sim.world import STABLE_PD_SOLVERS, PhysicsConfig

PHYSICS = "physics (PD + substeps)"
STABLE_PD = "  of which stable PD"
# the batched stable PD's parts (mhc.sim.stable_pd): the state read again before the second substep, the torques
# for all humanoids, their sends
BATCHED = {"_refresh_raw": "    state re-read", "torques": "    torques computed", "_send_torques": "    torque sends"}
TWICE = ("state read", "contact read", "action kernel", "post-physics kernel")
ONCE = ("resets", "top-ups")


class PartTimer:
    """Seconds spent in each part (first run in the step, and the run again at once) since the last reset."""

    def __init__(self):
        self.first, self.again = Counter(), Counter()

    def once(self, name: str, function):
        """function, timed as part `name`."""

        def timed(*args, **kwargs):
            start = time.perf_counter()
            result = function(*args, **kwargs)
            self.first[name] += time.perf_counter() - start
            return result

        return timed

    def twice(self, name: str, function, keep=None):
        """function, timed as part `name`, then run and timed again on the same arguments; keep: an array the
        function changes (the post-physics kernel advances the env's clock), put back as it was before the rerun."""

        def timed(*args, **kwargs):
            kept = None if keep is None else keep.copy()
            start = time.perf_counter()
            result = function(*args, **kwargs)
            middle = time.perf_counter()
            if keep is not None:
                after, keep[:] = keep.copy(), kept
            function(*args, **kwargs)
            if keep is not None:
                keep[:] = after
            self.first[name] += middle - start
            self.again[name] += time.perf_counter() - middle
            return result

        return timed

    def reset(self) -> None:
        self.first.clear()
        self.again.clear()


def time_physics(world, timer: PartTimer, entry: str) -> None:
    """Wrap a world's physics step (its method `entry`), and the stable PD work inside it, in timers: PyBullet's
    sends, or the batched stable PD's parts (see stable_pd_seconds)."""
    setattr(world, entry, timer.once(PHYSICS, getattr(world, entry)))
    world._send_stable_pd = timer.once(STABLE_PD, world._send_stable_pd)
    if world._batched_pd is not None:
        for attribute, name in BATCHED.items():
            owner = world._batched_pd if attribute == "torques" else world
            setattr(owner, attribute, timer.once(name, getattr(owner, attribute)))


def stable_pd_seconds(timer: PartTimer) -> float:
    """The stable PD work inside the physics: PyBullet's sends and the batched parts (one of them is zero)."""
    return timer.first[STABLE_PD] + sum(timer.first[name] for name in BATCHED.values())


def instrument(env: HumanoidVecEnv, timer: PartTimer) -> bool:
    """Wrap the env's physics, reads and kernels in timers (instance attributes, so nothing else changes); returns
    whether the physics and its reads are one call (BulletWorld.step_and_read), timed as one part."""
    world = env.pool.world
    one_call = world.step_and_read_arguments(env.pool.state, env.pool.contacts) is not None
    time_physics(world, timer, "step_and_read" if one_call else "step_flat")
    if not one_call:
        world.read_state = timer.twice("state read", world.read_state)
        world.ground_contacts = timer.twice("contact read", world.ground_contacts)
    env._start_next = timer.once("resets", env._start_next)
    env._write_ahead = timer.once("top-ups", env._write_ahead)
    env.actions.to_pd_targets_compiled = timer.twice("action kernel", env.actions.to_pd_targets_compiled)
    env._after_physics = timer.twice("post-physics kernel", env._after_physics, keep=env._views.t)
    return one_call


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, default=64, help="envs")
    parser.add_argument("--seconds", type=float, default=3.0, help="seconds of stepping a round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--solver", default="batched", choices=STABLE_PD_SOLVERS, help="the env's stable PD (the bare "
                        "loops keep PyBullet's)")  # fmt: skip
    args = parser.parse_args()
    if args.n < 1:
        parser.error(f"--n must be at least 1, got {args.n}")
    torch.set_num_threads(1)
    mplus = embedded_mplus()
    bare = PhysicsConfig(stable_pd_solver="bullet")
    # the parts as separate calls, to time each (the env's default fuses them into one: mhc.env.fused_step)
    config = EnvConfig(compiled=True, fused_step=False, physics=replace(bare, stable_pd_solver=args.solver))
    env = HumanoidVecEnv(args.n, EpisodeSampler(mplus, p_fallen=0.0, seed=0), config)
    # stable_pd.substeps_of_arrays: no parts to time
    fused = args.solver == "batched" and env.pool.world._calls is not None
    loop = EnvLoop(env)  # compiles the kernels
    timer = PartTimer()
    reads_inside = instrument(env, timer)
    sampler = EpisodeSampler(mplus, p_fallen=0.0, seed=0)
    references = {
        "replay": ReplayLoop(args.n, pickle.dumps(sampler), replace(config, physics=bare)),
        "settled": BareLoop(args.n, bare),
    }
    reference_timers = {name: PartTimer() for name in references}
    for name, reference in references.items():
        world = reference.world if name == "replay" else reference.worlds[0]
        time_physics(world, reference_timers[name], "step_pd_targets")
    rows: dict[str, list[float]] = {}
    for _ in range(args.rounds):
        timer.reset()
        env_steps, env_seconds = loop.run(args.seconds)
        steps = env_steps // args.n
        ms = lambda seconds, count: 1e3 * seconds / count
        in_parts = sum(timer.first.values()) - stable_pd_seconds(timer) + sum(timer.again.values())  # inside PHYSICS
        figures = {
            f"{name} first": ms(timer.first[name], steps) for name in (PHYSICS, *BATCHED.values(), *TWICE, *ONCE)
        }
        figures[f"{STABLE_PD} first"] = ms(stable_pd_seconds(timer), steps)
        figures.update({f"{name} again": ms(timer.again[name], steps) for name in TWICE})
        figures["rest"] = ms(env_seconds - in_parts, steps)
        figures["step"] = ms(env_seconds - sum(timer.again.values()), steps)
        for name, reference in references.items():
            reference_timers[name].reset()
            reference_steps, reference_seconds = reference.run(args.seconds)
            reference_steps //= args.n
            figures[f"{name} physics"] = ms(reference_timers[name].first[PHYSICS], reference_steps)
            figures[f"{name} stable PD"] = ms(stable_pd_seconds(reference_timers[name]), reference_steps)
            figures[f"{name} step"] = ms(reference_seconds, reference_steps)
        for name, value in figures.items():
            rows.setdefault(name, []).append(value)
    env.close()
    for reference in references.values():
        reference.close()
    median = {name: statistics.median(values) for name, values in rows.items()}
    print(f"N = {args.n}, in-process, compiled kernels, random actions; ms a control step, medians of {args.rounds} "
          f"rounds of {args.seconds:g} s (the env's step without the repeated runs)")  # fmt: skip
    print(f"{'part':<26} {'in the step':>12} {'again at once':>14} {'ratio':>6}")
    print(f"{PHYSICS + (' and reads' if reads_inside else ''):<26} {median[f'{PHYSICS} first']:>12.2f}")
    if fused:  # mhc.sim.stable_pd.substeps_of_arrays: the reads, torques, sends and steps in one call, not timed apart
        print(f"{STABLE_PD + ' (batched)':<26} {'(inside the physics: one compiled call through the C API)':>12}")
    else:
        print(f"{STABLE_PD + (' (batched)' if args.solver == 'batched' else ' sends'):<26} "
              f"{median[f'{STABLE_PD} first']:>12.2f}")  # fmt: skip
    if args.solver == "batched" and not fused:
        for name in BATCHED.values():
            print(f"{name:<26} {median[f'{name} first']:>12.2f}")
    for name in TWICE:
        first, again = median[f"{name} first"], median[f"{name} again"]
        if reads_inside and name in ("state read", "contact read"):
            print(f"{name:<26} {'(inside the physics call)':>12}")
        else:
            print(f"{name:<26} {first:>12.2f} {again:>14.2f} {first / again:>6.2f}")
    for name in ONCE:
        print(f"{name:<26} {median[f'{name} first']:>12.2f}")
    print(f"{'rest (Python between)':<26} {median['rest']:>12.2f}")
    print(f"{'step':<26} {median['step']:>12.2f}")
    for name in references:
        physics, reference_step = median[f"{name} physics"], median[f"{name} step"]
        print(f"{name} loop: physics {physics:.2f} (stable PD sends {median[f'{name} stable PD']:.2f}), the rest "
              f"{reference_step - physics:.2f}, step {reference_step:.2f}; "
              f"env / {name}: step time {median['step'] / reference_step:.2f}, physics "
              f"{median[f'{PHYSICS} first'] / physics:.2f}")  # fmt: skip


if __name__ == "__main__":
    main()
