"""Issue 25, must-show 2: does checking the follower's "good enough" break after each left/right
pair (``GreedyFollower.cpp``, ``oracle.choose_primitive``) instead of after the left turn alone
change the oracle's actions? Over random start/goal pairs on each shared scene, the oracle's
action sequence under both rules; every pair whose sequences differ is explained at its first
differing decision (the scores of that angle's two turns).

The rule before the change can only differ when a left turn's score exceeds GOOD_ENOUGH and the
right turn of the same angle scores higher still; at n = 0 both are the same forward primitive.
Both followers see the same states until the first decision the two rules make differently, so a
pair whose every decision (today's run) both rules agree on has the same actions under both; with
``--full`` each pair is also driven by the rule before the change and the sequences compared.

    nice -n 12 .venv/bin/python scripts/oracle_break_check.py --pairs 150 [--full] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

from pixnav_data.sim.agent import AgentState, step
from pixnav_data.sim.config import Action, SimConfig
from pixnav_data.sim.navmesh import NavMesh
from pixnav_data.sim.oracle import BAND_MARGIN, GOOD_ENOUGH, INITIAL_BEST, ShortestPathFollower, choose_primitive
from pixnav_data.sim.sceneqa import TRIAL_STEPS, sample_pair
from pixnav_data.sim.scenes import DEFAULT_SCENES_ROOT, load_scene, resolve_scenes


def choose_before(scores) -> int:
    """The rule before the change: the break checked right after each improvement, so a left turn
    above GOOD_ENOUGH stops the search before the right turn of its angle is looked at."""
    best, best_k = INITIAL_BEST, -1
    for k, score in enumerate(scores):
        if score > best:
            best, best_k = float(score), k
            if best > GOOD_ENOUGH:
                break
    return best_k


class Before(ShortestPathFollower):
    def _choose(self, scores):
        return choose_before(scores)


class Logged(ShortestPathFollower):
    """Today's follower, keeping the scores of each decision by the step it was made at."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.scores: dict[int, np.ndarray] = {}

    def _choose(self, scores):
        self.scores[len(self.history)] = np.array(scores)
        return choose_primitive(scores)


def drive(follower: ShortestPathFollower, nm: NavMesh, cfg: SimConfig, start: AgentState, max_steps: int) -> list:
    state, actions = start, []
    for _ in range(max_steps):
        a = follower.next_action(state)
        actions.append(int(a))
        if a == Action.STOP:
            break
        state, _ = step(state, a, nm, cfg)
    return actions


def explain(scores: np.ndarray) -> str:
    """Why the two rules pick differently at one decision, from its scores (a count's key)."""
    old, new = choose_before(scores), choose_primitive(scores)
    n = old // 2
    if old % 2 == 0 and new == old + 1 and scores[old] > GOOD_ENOUGH and scores[new] > scores[old]:
        return f"left {n} above {GOOD_ENOUGH}, right {n} higher"
    return f"other (before k={old}, now k={new})"


def check_scene(path: Path, cfg: SimConfig, pairs: int, seed: int, full: bool = True) -> dict:
    (ref,) = resolve_scenes([str(path)])
    nm = NavMesh.build(load_scene(ref), cfg)
    rng = np.random.default_rng(seed)
    out = {"scene": ref.id, "pairs": 0, "identical": 0, "differ": 0, "actions": 0, "decisions": 0,
           "decisions_differ": 0, "explanations": {}}
    for _ in range(pairs):
        pair = sample_pair(nm, rng)
        if pair is None:
            break
        start_pos, goal, l = pair
        start = AgentState(start_pos, float(rng.uniform(-math.pi, math.pi)), 0.0)
        band = l + BAND_MARGIN
        now = Logged(nm, cfg, goal, max_distance=band)
        a_now = drive(now, nm, cfg, start, TRIAL_STEPS)
        out["pairs"] += 1
        out["actions"] += len(a_now)
        out["decisions"] += len(now.scores)
        disagree = sorted(k for k, s in now.scores.items() if choose_before(s) != choose_primitive(s))
        out["decisions_differ"] += len(disagree)
        if full:
            a_before = drive(Before(nm, cfg, goal, max_distance=band), nm, cfg, start, TRIAL_STEPS)
        else:  # the same states up to the first decision the rules disagree on
            a_before = a_now if not disagree else None
        if a_now == a_before:
            out["identical"] += 1
            continue
        out["differ"] += 1
        first = disagree[0] if a_before is None else next(i for i, (x, y) in enumerate(zip(a_now, a_before)) if x != y)
        # the first differing action is a decision of today's follower (a committed primitive's
        # later turns are the same under both rules); its scores say why
        why = explain(now.scores[first]) if first in now.scores else "not at a scored decision"
        out["explanations"][why] = out["explanations"].get(why, 0) + 1
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", type=int, default=150, help="random pairs a scene")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scenes-root", type=Path, default=DEFAULT_SCENES_ROOT)
    ap.add_argument("--json", type=Path, default=None, help="write the counts here too")
    ap.add_argument("--full", action="store_true", help="also drive every pair by the rule before the change")
    ap.add_argument("--scene", action="append", default=None, help="only these scene files (default: every .glb)")
    args = ap.parse_args(argv)
    cfg = SimConfig()
    rows = []
    t0 = time.perf_counter()
    paths = [args.scenes_root / n for n in args.scene] if args.scene else sorted(args.scenes_root.glob("*.glb"))
    for path in paths:
        row = check_scene(path, cfg, args.pairs, args.seed, args.full)
        rows.append(row)
        print(f"{row['scene']:32s} pairs {row['pairs']:4d}  identical {row['identical']:4d}  differ {row['differ']:3d} "
              f"decisions {row['decisions']:6d} (rules disagree on {row['decisions_differ']})  "
              f"{row['explanations'] or ''}", flush=True)
    total = {k: sum(r[k] for r in rows) for k in ("pairs", "identical", "differ", "actions", "decisions",
                                                     "decisions_differ")}
    print(f"all {len(rows)} scenes: {total} in {time.perf_counter() - t0:.0f} s")
    if args.json:
        args.json.write_text(json.dumps({"scenes": rows, "total": total}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
