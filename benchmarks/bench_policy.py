"""Per-step cost of the truck's policy, :func:`stplan.traffic.step`, on a recorded SUMO run.

How it is measured: one SUMO run (``scenarios/case1.toml``, 1500 veh/h/lane, fast lateral
mode, 60 s; ``--scenario`` / ``--set`` change it) is recorded once: every call of the policy
(state, step input, context) and its result, and every answer of the planning services
(``ctx.plan``, ``ctx.abort_path``, ``ctx.evade``). The calls are then replayed through
``step`` with those services replaced by look-ups of the recorded answers, so the planning
cost is excluded and only the policy's own work is timed: the whole sequence, best of
``--repeat``, as microseconds of CPU time per step.

The replay is also an identity check: every replayed result (state, action, events, record)
must equal the recorded one exactly (floats bit for bit, NaN equal to NaN). With
``--cache FILE`` the recording is kept in a pickle and reused; a recording made with an
earlier version of the policy then checks that a change of the policy left its results
unchanged.

Usage: ``python benchmarks/bench_policy.py [--cache FILE] [--repeat 5] [--json]``
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import pickle
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from stplan.traffic import machine  # noqa: E402

DEFAULT_SETS = {"traffic.flow_veh_h_lane": 1500.0, "simulation.lateral_mode": "fast", "simulation.duration_s": 60.0}
_SERVICES = ("plan", "abort_path", "evade")


def _key(name: str, args: tuple):
    """Look-up key of a service call (the abort service's manoeuvre is identified by the step's time)."""
    if name == "abort_path":
        man, truck, t = args
        return (man.kind, man.t_start, truck, t)
    return args


def record(scenario: Path, sets: dict) -> dict:
    """Run the scenario and record the policy's calls, results and service answers."""
    import sumo_bridge
    from sumo_bridge import controller

    calls, answers, wrapped = [], {name: {} for name in _SERVICES}, {}

    def recording(name, fn):
        def call(*args):
            out = fn(*args)
            answers[name][_key(name, args)] = out
            return out
        return call

    def step(state, inp, ctx):
        rctx = wrapped.get(id(ctx))
        if rctx is None:
            rctx = dataclasses.replace(ctx, **{n: recording(n, getattr(ctx, n)) for n in _SERVICES
                                               if getattr(ctx, n) is not None})
            wrapped[id(ctx)] = rctx
        res = machine.step(state, inp, rctx)
        calls.append((state, inp, res))
        return res

    sc = sumo_bridge.load_scenario(scenario, sets)
    original = controller.policy_step
    controller.policy_step = step
    try:
        with tempfile.TemporaryDirectory() as tmp:
            sumo_bridge.run_scenario(sc, Path(tmp) / "run")
    finally:
        controller.policy_step = original
    (ctx,) = wrapped.values()  # one controlled truck
    fixed = {f.name: getattr(ctx, f.name) for f in dataclasses.fields(ctx) if f.name not in _SERVICES}
    return {"calls": calls, "answers": answers, "ctx": fixed, "has": [n for n in _SERVICES if getattr(ctx, n) is not None]}


def replay_context(rec: dict) -> machine.PolicyContext:
    """The recorded context with its services answering from the recording."""
    def looking_up(name):
        table = rec["answers"][name]
        return lambda *args: table[_key(name, args)]

    return machine.PolicyContext(**rec["ctx"], **{n: looking_up(n) for n in rec["has"]})


def same(a, b) -> bool:
    """Exact equality of two results: dataclasses field by field, NaN equal to NaN, arrays element-wise."""
    if type(a) is not type(b):
        return False
    if isinstance(a, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    if isinstance(a, np.ndarray):
        return a.shape == b.shape and bool(np.array_equal(a, b, equal_nan=a.dtype.kind == "f"))
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if dataclasses.is_dataclass(a):
        return all(same(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))
    if hasattr(a, "__dict__") and not callable(a):
        return same(vars(a), vars(b))
    return a == b


def check(rec: dict, ctx) -> int:
    """Replay every call once; the index of the first result that differs from the recording, -1 if none."""
    for i, (state, inp, want) in enumerate(rec["calls"]):
        if not same(machine.step(state, inp, ctx), want):
            return i
    return -1


def time_replay(rec: dict, ctx, repeat: int) -> float:
    """Best CPU time [s] of one replay of every call (CPU, not wall time: other jobs share the cores)."""
    calls = [(s, i) for s, i, _ in rec["calls"]]
    step = machine.step
    best = math.inf
    for _ in range(repeat):
        t0 = time.process_time()
        for state, inp in calls:
            step(state, inp, ctx)
        best = min(best, time.process_time() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", type=Path, default=ROOT / "scenarios" / "case1.toml")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scenario override (JSON value)")
    ap.add_argument("--cache", type=Path, help="pickle of the recording: read if present, else written")
    ap.add_argument("--repeat", type=int, default=20, help="replays timed (the best counts)")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = ap.parse_args()
    sets = dict(DEFAULT_SETS)
    for kv in args.set:
        k, v = kv.split("=", 1)
        sets[k] = json.loads(v) if v[:1] in "-0123456789[{tfn\"" else v
    if args.cache is not None and args.cache.exists():
        rec = pickle.loads(args.cache.read_bytes())
    else:
        rec = record(args.scenario, sets)
        if args.cache is not None:
            args.cache.write_bytes(pickle.dumps(rec))
    ctx = replay_context(rec)
    first_diff = check(rec, ctx)
    n = len(rec["calls"])
    wall = time_replay(rec, ctx, args.repeat)
    modes: dict[str, int] = {}
    for state, _, _ in rec["calls"]:
        modes[state.mode] = modes.get(state.mode, 0) + 1
    out = {"steps": n, "us_per_step": 1e6 * wall / n, "identical": first_diff < 0, "first_diff": first_diff,
           "modes": modes}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"{n} steps ({', '.join(f'{k} {v}' for k, v in modes.items())}): {out['us_per_step']:.1f} us per step; "
              + ("results identical to the recording" if first_diff < 0 else f"RESULT DIFFERS at step {first_diff}"))
    if first_diff >= 0:
        sys.exit(1)


if __name__ == "__main__":
    main()
