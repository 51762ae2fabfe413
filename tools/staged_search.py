"""Staged CMA-ES search for a gait (exploration driver; FEASIBILITY.md's recipe).

Stage 1 optimises speed/survival without the effort term on a short t_max, lengthening t_max once
the best candidate survives it; the final stage uses the preset's full objective.
Usage: python tools/staged_search.py PRESET OUT.toml [--seed S] [--threads N] [--hours H]
"""
from __future__ import annotations

import argparse
import dataclasses
import pickle
import sys
import time
from pathlib import Path

import cma
import numpy as np

from reflexcore import pathway
from reflexcore.evaluate import evaluate_batch
from reflexcore.preset import load_preset, save_preset


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("preset")
    ap.add_argument("out")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--sigma", type=float, default=0.2)
    ap.add_argument("--popsize", type=int, default=16)
    ap.add_argument("--stages", default="3,6,12,20,30")
    ap.add_argument("--no-effort-until", type=float, default=30.0, help="t_max at which w_act switches on")
    a = ap.parse_args(argv)
    preset = load_preset(a.preset)
    stages = [float(x) for x in a.stages.split(",")]
    stage = 0
    obj0 = preset.objective
    t0 = time.time()
    x0 = preset.params.copy()
    es = cma.CMAEvolutionStrategy(x0, a.sigma, {"bounds": [pathway.LOWER.tolist(), pathway.UPPER.tolist()],
                                               "popsize": a.popsize, "seed": a.seed, "verbose": -9})
    best = (np.inf, x0, None)
    gen = 0
    log = open(a.out + ".log", "a")
    while time.time() - t0 < a.hours * 3600:
        t_max = stages[stage]
        effort_on = t_max >= a.no_effort_until
        obj = dataclasses.replace(obj0, t_max=t_max, w_act=obj0.w_act if effort_on else 0.0)
        p = dataclasses.replace(preset, objective=obj)
        X = np.array(es.ask())
        X = np.clip(X, pathway.LOWER, pathway.UPPER)
        ev = evaluate_batch(X, p, nthread=a.threads)
        es.tell(list(X), list(ev.cost))
        gen += 1
        i = int(np.argmin(ev.cost))
        msg = (f"gen {gen} stage t_max={t_max} eff={effort_on} best {ev.cost[i]:.3f} t_sim {ev.t_sim[i]:.2f} "
               f"d {ev.distance[i]:.2f} median {np.median(ev.cost):.3f} sigma {es.sigma:.3f} wall {time.time()-t0:.0f}")
        print(msg, file=log, flush=True)
        if gen % 10 == 0:
            print(msg, flush=True)
        if ev.cost[i] < best[0] or best[2] != (t_max, effort_on):
            best = (ev.cost[i], X[i].copy(), (t_max, effort_on))
            out = dataclasses.replace(preset, params=X[i].copy(), meta={**preset.meta, "search": {
                "tool": "tools/staged_search.py", "seed": a.seed, "generation": gen, "stage_t_max": t_max,
                "effort": effort_on, "J_stage": float(ev.cost[i]), "t_sim": float(ev.t_sim[i]),
                "distance": float(ev.distance[i]), "wall_s": round(time.time() - t0, 1)}})
            save_preset(out, a.out)
        # advance a stage when the best of this generation survives the whole stage
        v = ev.distance[i] / t_max
        v_need = 0.6 * abs(obj0.v_tgt) if obj0.sv == 0 else 0.6
        sign = np.sign(obj0.v_tgt) if obj0.sv == 0 else obj0.sv
        if ev.t_sim[i] >= t_max - 1e-6 and sign * v >= v_need and stage + 1 < len(stages):
            stage += 1
            best = (np.inf, X[i].copy(), None)
            print(f"--> stage {stage}: t_max {stages[stage]}", file=log, flush=True)
            es = cma.CMAEvolutionStrategy(X[i], max(es.sigma, 0.05), {"bounds": [pathway.LOWER.tolist(), pathway.UPPER.tolist()],
                                                                    "popsize": a.popsize, "seed": a.seed + stage, "verbose": -9})
    return 0


if __name__ == "__main__":
    sys.exit(main())
