"""`reflexgait report`: Table 1/2 rows measured from the presets, and figures like the paper's Figs. 2-3."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from reflexcore import gait, stability, step_size
from reflexcore.names import MUSCLE_BASES, N_PER_LEG
from reflexcore.pathway import KEY_OF_BASE
from reflexcore.preset import list_presets, load_preset, objective_for
from reflexcore.simulator import simulate
from reflexcore.summary import no_cycle_reason, summarize

from .outputs import OutputError, atomic_output, check_output, write_text

PAPER_TABLE1 = {  # Bunz et al. 2025, Table 1: velocity (m/s), stride length (m), stride duration (s)
    "walk_fwd": (1.20, 1.11, 0.92), "walk_bkw": (-1.21, -0.83, 0.69), "hop_fwd": (1.22, 0.54, 0.44),
    "hop_bkw": (-1.39, -0.54, 0.38), "run": (3.42, 1.94, 0.57),
}
CURVE_LABELS = {"hip_deg": "hip flexion (deg)", "knee_deg": "knee flexion (deg)",
                "ankle_deg": "ankle dorsiflexion (deg)", "grf_y_bw": "vertical GRF (BW)"}


def add_parser(sub) -> None:
    p = sub.add_parser("report", help="Table 1/2 rows and gait-cycle figures for the presets")
    p.add_argument("presets", nargs="*", help="preset names or files (default: all shipped presets)")
    p.add_argument("--out", default="report", help="folder for the PNG figures and report.json (default: report/)")
    from .cli import add_force, duration_type
    p.add_argument("--duration", type=duration_type(), default=None,
                   help="simulated time (s); default each preset's t_max")
    p.add_argument("--step-sweep", type=_sweep_count, default=11, metavar="N",
                   help="also run each preset at N time steps from 1 ms down to 0.5 ms (step_sweep.png and a table; "
                        "default 11: every 0.05 ms; 0 skips it)")
    add_force(p)
    p.set_defaults(func=run)


def _sweep_count(text: str) -> int:
    """argparse type of --step-sweep: 0 (off) or a count in [2, 101]."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if n != 0 and not 2 <= n <= 101:
        raise argparse.ArgumentTypeError(f"{n} out of range: 0 or [2, 101]")
    return n


def cycle_activations(r, strikes, n=51) -> np.ndarray:
    """(n, N_PER_LEG) mean right-leg activation over the gait cycle."""
    pct = np.linspace(0, 1, n)
    cycles = list(zip(strikes[:-1], strikes[1:]))
    if not cycles:
        return np.full((n, N_PER_LEG), np.nan)
    return np.mean([[np.interp(a + pct * (b - a), r.time, r.activation[:, j]) for j in range(N_PER_LEG)] for a, b in cycles],
                   axis=0).T


def cycle_figure(name: str, r, s: dict):
    """The matplotlib Figure of one run, like the paper's Figs. 2-3: hip, knee, ankle and vertical
    GRF over the mean right-leg cycle against the human curves, and the muscle activations below.
    A run without a complete analysed cycle gets one panel saying why, not eight empty ones."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from reflexcore.summary import no_cycle_text

    g = gait.analyze(r.time, r.coords, r.grf, r.com, r.body_weight, r.fell)
    curves = gait.cycle_curves(r.time, r.coords, r.grf[:, 0, 1], g.analysed_strikes_r, body_weight=r.body_weight)
    if curves["n_cycles"] == 0:
        fig, ax = plt.subplots(figsize=(15, 2.2), constrained_layout=True)
        ax.set_axis_off()
        ax.text(0.5, 0.62, f"{name}: no gait-cycle figure", ha="center", va="center", fontsize=15, weight="bold")
        ax.text(0.5, 0.28, no_cycle_text(s, g.t_start, len(g.analysed_strikes_r)), ha="center", va="center",
                fontsize=11, wrap=True)
        return fig
    ref = gait.load_reference(s["reference"])
    acts = cycle_activations(r, np.asarray(g.analysed_strikes_r))
    fig, axes = plt.subplots(2, 4, figsize=(15, 6.5), constrained_layout=True)
    for ax, (key, label), tag in zip(axes[0], CURVE_LABELS.items(), ("hip", "knee", "ankle", "grf")):
        ax.plot(ref["cycle_pct"], ref[key], color="0.6", lw=6, alpha=0.6, label=f"human ({s['reference']})")
        ax.plot(curves["cycle_pct"], curves[key], color="C3", lw=2, label="model")
        R = s.get(f"R_{tag}")
        ax.set_title(f"{label}\nR = {R:.2f}, shift {s.get(f'shift_{tag}'):.0f}%" if R is not None else label)
        ax.set_xlabel("gait cycle (%)")
    axes[0, 0].legend(loc="best", fontsize=8)
    for j, base in enumerate(MUSCLE_BASES):
        ax = axes[1, j % 4] if j < 8 else axes[1, 3]
        ax.plot(curves["cycle_pct"], acts[:, j], lw=1.8, label=KEY_OF_BASE[base])
    for ax in axes[1]:
        ax.set_ylim(0, 1.02)
        ax.set_xlabel("gait cycle (%)")
        ax.set_ylabel("activation")
        ax.legend(fontsize=8, ncol=2)
    v = s["velocity"]
    fig.suptitle(f"{name}: {s['gait']}, {'fell at %.2f s' % s['t_sim'] if s['fell'] else 'no fall in %.0f s' % s['t_sim']}, "
                 f"v = {v:.2f} m/s, {curves['n_cycles']} cycles averaged (right leg)" if v is not None else name)
    return fig


def save_png(fig, path: Path, dpi: int) -> Path:
    """Write a matplotlib Figure to path as PNG (atomically) and close it; returns path."""
    import matplotlib.pyplot as plt

    try:
        with atomic_output("--out", path) as tmp:
            fig.savefig(tmp, dpi=dpi, format="png")
    finally:
        plt.close(fig)
    return path


def figure(name: str, r, s: dict, out: Path) -> Path:
    """Write the cycle figure of one run to OUT/<name>_cycle.png (atomically); returns its path."""
    return save_png(cycle_figure(name, r, s), out / f"{name}_cycle.png", dpi=90)


def sweep_figure(rows: list[tuple[str, dict]], out: Path) -> Path:
    """Write OUT/step_sweep.png (atomically): a preset per row, a time step per column; left, the time each
    run lasted (s); right, its velocity over whole strides less the 1 ms run's (m/s), blank where it fell.
    Returns its path."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [name for name, _ in rows]
    sweeps = [s["step_sweep"] for _, s in rows]
    ms = [f"{r['timestep'] * 1e3:.3g}" for r in sweeps[0]]
    t = np.array([[r["t_sim"] for r in sw] for sw in sweeps])
    t_max = np.array([s["t_max"] for _, s in rows])
    v = np.array([[np.nan if r["velocity"] is None or r["fell"] else r["velocity"] for r in sw] for sw in sweeps])
    dv = v - v[:, :1]
    h = 1.2 + 0.32 * len(rows)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(15, h), constrained_layout=True)
    im1 = a1.imshow(t / t_max[:, None], cmap="RdYlGn", vmin=0, vmax=1, aspect="auto")
    im2 = a2.imshow(dv, cmap="coolwarm", vmin=-0.15, vmax=0.15, aspect="auto")
    for i in range(len(rows)):
        for j in range(len(ms)):
            lasted = not sweeps[i][j]["fell"]
            a1.text(j, i, "ok" if lasted else f"{t[i, j]:.1f}", ha="center", va="center", fontsize=7)
            if np.isfinite(dv[i, j]):
                a2.text(j, i, f"{dv[i, j]:+.2f}", ha="center", va="center", fontsize=7)
    for ax in (a1, a2):
        ax.set_xticks(range(len(ms)), ms)
        ax.set_yticks(range(len(names)), names)
        ax.set_xlabel("time step (ms)")
    a1.set_title("Time each run lasted (s; ok: the whole run)")
    a2.set_title("Velocity over whole strides minus the 1 ms run's (m/s; blank: it fell)")
    fig.colorbar(im1, ax=a1, label="fraction of the run lasted", shrink=0.8)
    fig.colorbar(im2, ax=a2, label="m/s", shrink=0.8)
    return save_png(fig, out / "step_sweep.png", dpi=80)


PROBES = 3  # twin pairs per preset (probe seeds 0, 1, 2: the gait tests' and docs/results.md's)


def twin_report(p, s: dict, t_end: float) -> dict:
    """The gait row's stability of a preset with strides: its twins' fall times (s, t_end if they last),
    their growth per stride (None where too few strides to estimate), stability.growth_bound for its
    strides, and whether it settles: no fall, every growth below that bound and every twin lasting t_end."""
    none = {"twins_fall_at": None, "growth_per_stride": None, "growth_bound": None, "twins_settle": False,
            "twins_eps": None}
    if not s["stride_duration"]:
        return none
    tw = stability.preset_twins(p, t_end, probes=PROBES)
    growth = [None if g >= stability.NO_ESTIMATE else float(g) for g in tw.growth]
    bound = stability.growth_bound(t_end, abs(s["stride_duration"]))
    settle = (not s["fell"] and all(g is not None and g < bound for g in growth)
              and bool(np.all(tw.survival >= t_end - 1e-6)))
    return {"twins_fall_at": [float(x) for x in tw.survival], "growth_per_stride": growth, "growth_bound": bound,
            "twins_settle": settle, "twins_eps": [float(e) for e in tw.eps]}


def fmt(v, spec=".2f") -> str:
    return "-" if v is None else format(v, spec)


def run(args) -> int:
    names = args.presets or list_presets()
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out}: is a file; give a folder for the figures and report.json")
    presets = [load_preset(name) for name in names]  # every preset checked before the first simulation
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"--out {out}: cannot create the folder: {e.strerror}") from None
    sweep = args.step_sweep
    files = [out / "report.json", *(out / f"{p.name}_cycle.png" for p in presets)]
    for f in files + ([out / "step_sweep.png"] if sweep else []):
        check_output("--out", f, force=args.force)
    rows = []
    for p in presets:
        obj = objective_for(p, args.duration)
        r = simulate(p.params, p.qpos_si(), p.qvel_si(), obj.t_max, physics=p.physics)
        s = summarize(r, obj)
        s["figure"] = str(figure(p.name, r, s, out))
        s["figure_note"] = no_cycle_reason(r)
        s.update(twin_report(p, s, obj.t_max))
        if sweep:
            s["step_sweep"] = step_size.step_sweep(p, step_size.sweep_steps(sweep), obj.t_max)
        rows.append((p.name, s))
    print("Table 1 (measured; paper's value in brackets)")
    print("| preset | fell | gait | velocity (m/s) | stride length (m) | stride duration (s) | J |")
    print("|---|---|---|---|---|---|---|")
    for name, s in rows:
        pv, pl, pd = PAPER_TABLE1.get(name, (None, None, None))
        print(f"| {name} | {'at %.2f s' % s['t_sim'] if s['fell'] else 'no'} | {s['gait']} | {fmt(s['velocity'])} ({fmt(pv)}) | "
              f"{fmt(s['stride_length'])} ({fmt(pl)}) | {fmt(s['stride_duration'])} ({fmt(pd)}) | {fmt(s['cost'])} |")
    print("\nTable 2 (max cross-correlation R against human curves, shift in % of cycle)")
    print("| preset | reference | hip R | knee R | ankle R | vertical GRF R | stance knee peak (deg past straight) |")
    print("|---|---|---|---|---|---|---|")
    for name, s in rows:
        cells = [f"{fmt(s[f'R_{c}'])} ({fmt(s[f'shift_{c}'], '.0f')}%)" for c in ("hip", "knee", "ankle", "grf")]
        cells.append(fmt(s["knee_stance_peak"], "+.1f"))
        print(f"| {name} | {s['reference']} | " + " | ".join(cells) + " |")
    print(f"\nStability: twins {stability.EPS:g} rad/s apart in their start velocities along probes 0-{PROBES - 1} "
          f"(* {', '.join(f'{e:g}' for e in stability.EPS_LADDER[1:])} rad/s where {stability.EPS:g} leaves the "
          f"linear regime within {stability.MIN_STRIDES} strides), over the same time; growth of their difference "
          "per stride (e-folds, from the right heel strikes) against the bound at which round-off alone reaches "
          "order 1 in that time")
    print("| preset | twins fall at (s) | growth per stride | bound | growth below the bound, twins last |")
    print("|---|---|---|---|---|")
    for name, s in rows:
        if s["twins_fall_at"] is None:
            print(f"| {name} | - | - | - | no: {'falls at %.2f s, ' % s['t_sim'] if s['fell'] else ''}no strides |")
            continue
        verdict = "yes" if s["twins_settle"] else ("no: falls itself at %.2f s" % s["t_sim"] if s["fell"] else "no")
        print(f"| {name} | {', '.join(f'{x:.1f}' for x in s['twins_fall_at'])} | "
              f"{', '.join(fmt(g) + ('*' if e != stability.EPS else '') for g, e in zip(s['growth_per_stride'], s['twins_eps']))} | "
              f"{fmt(s['growth_bound'])} | {verdict} |")
    if sweep:
        print(f"\nTime steps: each preset run at {sweep} steps from 1 ms down to 0.5 ms over the same time "
              f"(step_sweep.png); a gait of the physics lasts at every one")
        print("| preset | lasts at | falls at (step: time) |")
        print("|---|---|---|")
        for name, s in rows:
            sw = s["step_sweep"]
            falls = [f"{r['timestep'] * 1e3:.3g} ms: {r['t_sim']:.1f} s" for r in sw if r["fell"]]
            n_last = len(step_size.lasting_steps(sw))
            print(f"| {name} | {n_last} of {len(sw)} | {', '.join(falls) or '-'} |")
        sweep_figure(rows, out)
    notes = [(name, s["figure_note"]) for name, s in rows if s["figure_note"]]
    if notes:
        print("\nNo gait-cycle figure (its PNG says so):")
        for name, note in notes:
            print(f"- {name}: {note}")
    write_text("--out", out / "report.json", json.dumps({n: s for n, s in rows}, indent=1))
    print(f"\nfigures and report.json in {out}/")
    return 0
