"""Gait analysis from plain trajectory arrays: contacts, strides, gait class, cycle curves, R vs. human data.

Inputs are arrays, not a simulator object: time (T,) s; coords (T, 9) in names.COORDS order (rad, m);
grf (T, 2, 2) N as [sample][leg r, l][x forward, y vertical]; com (T, 2) whole-body COM x, y (m).

Conventions and thresholds (all module constants):
- Contact: vertical GRF > threshold_bw * body_weight (default 5% BW). Chatter: gaps in one foot's
  contact shorter than MIN_GAP (30 ms) are filled first, then contacts shorter than MIN_CONTACT
  (30 ms) are dropped (a contact cut by the start or end of the record is kept). A heel strike is a contact onset (the first sample in contact); a contact
  already present at the first sample is not one. A stride runs from one heel strike of a leg to
  its next.
- Transient: by default the first third of the run is skipped (t_skip = t0 + duration/3), as the
  paper measures on the limit cycle; only heel strikes at t >= t_skip count.
- Cycle window: from the first to the last counted heel strike of the reference leg (the right
  leg, or the left if it has more strides). Mean velocity, double support and flight are averaged
  over it (whole cycles, so exact for a periodic gait); without a complete stride, over
  [t_skip, end].
- Stride length: COM x displacement over a stride, signed (negative when walking backward, as
  the paper's Table 1); stride length and duration are means over the strides of both legs.
- Duty factor: stance time / stride duration per leg, mean over that leg's strides.
- Phase: where the left heel strike falls within the right stride, 0..1 (circular mean over the
  right strides): ~0.5 alternating, ~0 (or ~1) in-phase.
- Class: 'fall' if fell; 'too short to classify' if it moves (|v| >= 0.1 m/s) with fewer than
  MIN_STRIDES (2) strides of either leg in an analysed window shorter than MIN_STRIDES *
  MAX_STRIDE_S (4 s: the run was too short to show two strides, not a gait without them);
  'stand' if fewer than 2 strides or |v| < 0.1 m/s; 'hop' if in-phase
  (phase < 0.15 or > 0.85) with flight > 2%; 'walk' if alternating (0.35 <= phase <= 0.65) with
  double support > 0 and flight < 2%; 'run' if alternating with flight > 2% and double support
  < 2%; otherwise 'irregular'.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .names import COORDS, KNEES

CONTACT_THRESHOLD_BW = 0.05
MIN_CONTACT = 0.030  # s
MIN_GAP = 0.030  # s
STAND_SPEED = 0.1  # m/s
PHASE_INPHASE = 0.15  # phase < this or > 1 - this: in-phase
PHASE_ALTERNATING = (0.35, 0.65)
FLIGHT_MIN = 0.02  # fraction of the cycle
DOUBLE_SUPPORT_RUN_MAX = 0.02
MIN_STRIDES = 2      # strides of one leg in the analysed window needed to classify a gait
MAX_STRIDE_S = 2.0   # s: the slowest stride expected; a window of MIN_STRIDES of them holds MIN_STRIDES strides
TOO_SHORT = "too short to classify"

REFERENCE_DIR = Path(__file__).parent / "data" / "gait"
REFERENCE_FILES = {"walk": "winter_walk.csv", "run": "hamner2013_run.csv"}
CURVE_KEYS = ("hip_deg", "knee_deg", "ankle_deg", "grf_y_bw")

_I_HIP, _I_KNEE, _I_ANKLE = (COORDS.index(c) for c in ("hip_flexion_r", "knee_angle_r", "ankle_angle_r"))


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[(start, stop)) index ranges where a 1-D bool mask is True."""
    m = np.concatenate(([False], np.asarray(mask, dtype=bool), [False]))
    edges = np.flatnonzero(m[1:] != m[:-1])
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


def _weights(time: np.ndarray) -> np.ndarray:
    """Duration (s) each sample stands for: t_{k+1} - t_k, the last sample repeating the previous step."""
    if time.size < 2:
        return np.zeros(time.size)
    d = np.diff(time)
    return np.append(d, d[-1])


def contact(time, grf_y, threshold_n: float) -> np.ndarray:
    """(T,) bool foot contact from vertical GRF (N) > threshold_n, with gaps < MIN_GAP filled and
    contacts < MIN_CONTACT dropped (in that order); runs cut by the start or end of the record
    are kept as they are (their length is unknown)."""
    t = np.asarray(time, dtype=float)
    c = np.asarray(grf_y, dtype=float) > threshold_n
    w = _weights(t)
    for a, b in _runs(~c):
        if a > 0 and b < c.size and w[a:b].sum() < MIN_GAP:
            c[a:b] = True
    for a, b in _runs(c):
        if a > 0 and b < c.size and w[a:b].sum() < MIN_CONTACT:  # runs cut by the record's ends stay
            c[a:b] = False
    return c


def heel_strikes(contact_mask) -> np.ndarray:
    """Sample indices of contact onsets (a contact at sample 0 is not an onset)."""
    return np.array([a for a, _ in _runs(contact_mask) if a > 0], dtype=np.int64)


@dataclass
class GaitSummary:
    """Gait measures of one trajectory (see module docstring for every convention). Units: s, m, m/s;
    fractions 0..1; NaN where undefined (to_dict gives None there)."""
    gait_class: str
    fell: bool
    t_start: float  # analysis start (t_skip)
    t_end: float
    t_cycle_start: float
    t_cycle_end: float
    mean_velocity: float
    stride_length: float
    stride_duration: float
    n_strides_r: int
    n_strides_l: int
    duty_factor_r: float
    duty_factor_l: float
    double_support: float
    flight: float
    phase: float
    threshold_n: float
    heel_strikes_r: tuple[float, ...]  # all heel strikes of the run (s)
    heel_strikes_l: tuple[float, ...]

    @property
    def n_strides(self) -> int:
        """Strides of the leg with more of them in the analysed window (what classification counts)."""
        return max(self.n_strides_r, self.n_strides_l)

    @property
    def analysed_strikes_r(self) -> tuple[float, ...]:
        """Right heel strikes at or after t_start: what cycle_curves should average."""
        return tuple(t for t in self.heel_strikes_r if t >= self.t_start)

    @property
    def analysed_strikes_l(self) -> tuple[float, ...]:
        return tuple(t for t in self.heel_strikes_l if t >= self.t_start)

    def to_dict(self) -> dict:
        """JSON-friendly dict: NaN -> None, tuples -> lists."""
        def clean(v):
            if isinstance(v, float) and not math.isfinite(v):
                return None
            if isinstance(v, (tuple, list)):
                return [clean(x) for x in v]
            return v
        return {k: clean(v) for k, v in asdict(self).items()}


def _mean(xs) -> float:
    return float(np.mean(xs)) if len(xs) else float("nan")


def too_short(n_strides: int, velocity: float, window_s: float) -> bool:
    """Whether a run that moves (|velocity| >= STAND_SPEED, m/s) saw fewer than MIN_STRIDES strides
    only because its analysed window (s, after the skipped transient) is too short to hold them."""
    return (n_strides < MIN_STRIDES and math.isfinite(velocity) and abs(velocity) >= STAND_SPEED
            and window_s < MIN_STRIDES * MAX_STRIDE_S)


def duration_to_classify(stride_duration: float, skip_fraction: float = 1.0 / 3.0) -> float:
    """Simulated seconds a run needs so that its analysed window (the run less its first
    `skip_fraction`) holds MIN_STRIDES strides of one leg wherever the first heel strike falls:
    MIN_STRIDES + 1 strides of `stride_duration` s (MAX_STRIDE_S when it is unknown), rounded up
    to whole seconds."""
    stride = stride_duration if math.isfinite(stride_duration) and stride_duration > 0 else MAX_STRIDE_S
    return float(math.ceil((MIN_STRIDES + 1) * stride / (1.0 - skip_fraction) - 1e-9))


def too_short_text(n_strides: int, stride_duration: float) -> str:
    """The gait line of a run too short to classify: what it needs and how long a run would do,
    e.g. 'too short to classify (needs 2 strides of one leg after the first third, saw 1; simulate
    5 s or more)'."""
    return (f"{TOO_SHORT} (needs {MIN_STRIDES} strides of one leg after the first third, saw {n_strides}; "
            f"simulate {duration_to_classify(stride_duration):g} s or more)")


def classify(fell: bool, n_strides: int, velocity: float, phase: float, double_support: float,
             flight: float, window_s: float = math.inf) -> str:
    """Gait class from the summary measures (thresholds in the module docstring); window_s is the
    analysed window's length (s)."""
    if fell:
        return "fall"
    if too_short(n_strides, velocity, window_s):
        return TOO_SHORT
    if n_strides < MIN_STRIDES or not math.isfinite(velocity) or abs(velocity) < STAND_SPEED:
        return "stand"
    if not math.isfinite(phase):
        return "irregular"
    in_phase = phase < PHASE_INPHASE or phase > 1.0 - PHASE_INPHASE
    alternating = PHASE_ALTERNATING[0] <= phase <= PHASE_ALTERNATING[1]
    if in_phase and flight > FLIGHT_MIN:
        return "hop"
    if alternating and double_support > 0 and flight < FLIGHT_MIN:
        return "walk"
    if alternating and flight > FLIGHT_MIN and double_support < DOUBLE_SUPPORT_RUN_MAX:
        return "run"
    return "irregular"


CLASSES = ("walk", "hop", "run")  # the gait classes a search can aim for (class_error)


def class_error(target: str, phase, flight, double_support) -> np.ndarray:
    """How far each gait (arrays of phase 0..1, flight and double support as cycle fractions) is from
    the centre of class `target` (classify's thresholds), 0 there, up to 3; 3 where a measure is NaN
    (no whole stride). Phase: |phase - 0.5| / 0.5 for walk and run (0 alternating, 1 in-phase), its
    distance from in-phase / 0.5 for hop. Flight: walk min(flight / 2 FLIGHT_MIN, 1), hop and run
    max(1 - flight / 2 FLIGHT_MIN, 0). Double support: walk 1 without any, run min(ds / 2
    DOUBLE_SUPPORT_RUN_MAX, 1). A search ranks by it where a class has to be reached, not only a speed."""
    if target not in CLASSES:
        raise ValueError(f"class target = {target!r} not one of {', '.join(CLASSES)}")
    ph, fl, ds = (np.asarray(x, float) for x in (phase, flight, double_support))
    off = np.abs(ph - 0.5) / 0.5
    e = 1.0 - off if target == "hop" else off
    if target == "walk":
        e = e + np.minimum(fl / (2 * FLIGHT_MIN), 1.0) + (ds <= 0.0)
    else:
        e = e + np.maximum(1.0 - fl / (2 * FLIGHT_MIN), 0.0)
        if target == "run":
            e = e + np.minimum(ds / (2 * DOUBLE_SUPPORT_RUN_MAX), 1.0)
    return np.where(np.isfinite(ph) & np.isfinite(fl) & np.isfinite(ds), e, 3.0)


def analyze(time, coords, grf, com, body_weight: float, fell: bool, *,
            threshold_bw: float = CONTACT_THRESHOLD_BW, t_skip: float | None = None) -> GaitSummary:
    """Summarise a trajectory: contacts, strides, velocity, duty factor, double support, flight,
    left/right phase and gait class (module docstring gives every convention)."""
    t = np.asarray(time, dtype=float)
    q = np.asarray(coords, dtype=float)
    g = np.asarray(grf, dtype=float)
    x = np.asarray(com, dtype=float)[:, 0]
    T = t.size
    if t.ndim != 1 or q.shape != (T, len(COORDS)) or g.shape != (T, 2, 2) or np.shape(com) != (T, 2):
        raise ValueError(f"expected time (T,), coords (T, {len(COORDS)}), grf (T, 2, 2), com (T, 2); got "
                         f"{t.shape}, {q.shape}, {g.shape}, {np.shape(com)}")
    if T < 2:
        raise ValueError("need at least 2 samples")
    thr = threshold_bw * float(body_weight)
    c = [contact(t, g[:, leg, 1], thr) for leg in (0, 1)]
    hs = [heel_strikes(m) for m in c]
    t_start = float(t[0] + (t[-1] - t[0]) / 3.0) if t_skip is None else float(t_skip)
    t_end = float(t[-1])
    used = [h[t[h] >= t_start] for h in hs]
    strides = [list(zip(u[:-1].tolist(), u[1:].tolist())) for u in used]
    w = np.append(np.diff(t), 0.0)  # left rule: sample k covers [t_k, t_{k+1})

    ref = 0 if len(strides[0]) >= len(strides[1]) else 1
    if strides[ref]:
        ia, ib = int(used[ref][0]), int(used[ref][-1])
    else:
        ia, ib = int(np.searchsorted(t, t_start)), T - 1
        ia = min(ia, T - 1)
    dur = t[ib] - t[ia]
    if dur > 0:
        velocity = float((x[ib] - x[ia]) / dur)
        both = c[0] & c[1]
        neither = ~c[0] & ~c[1]
        double_support = float(np.sum(w[ia:ib] * both[ia:ib]) / dur)
        flight = float(np.sum(w[ia:ib] * neither[ia:ib]) / dur)
    else:
        velocity = double_support = flight = float("nan")

    all_strides = strides[0] + strides[1]
    stride_duration = _mean([t[b] - t[a] for a, b in all_strides])
    stride_length = _mean([x[b] - x[a] for a, b in all_strides])
    duty = [_mean([np.sum(w[a:b] * c[leg][a:b]) / (t[b] - t[a]) for a, b in strides[leg]]) for leg in (0, 1)]

    phases = []
    tl = t[used[1]]
    for a, b in strides[0]:
        inside = tl[(tl >= t[a]) & (tl < t[b])]
        phases += [(v - t[a]) / (t[b] - t[a]) for v in inside]
    if phases:
        ang = 2 * np.pi * np.asarray(phases)
        phase = float((math.atan2(np.mean(np.sin(ang)), np.mean(np.cos(ang))) / (2 * np.pi)) % 1.0)
    else:
        phase = float("nan")

    n_strides = max(len(strides[0]), len(strides[1]))
    return GaitSummary(
        gait_class=classify(bool(fell), n_strides, velocity, phase, double_support, flight, t_end - t_start),
        fell=bool(fell), t_start=t_start, t_end=t_end,
        t_cycle_start=float(t[ia]), t_cycle_end=float(t[ib]),
        mean_velocity=velocity, stride_length=stride_length, stride_duration=stride_duration,
        n_strides_r=len(strides[0]), n_strides_l=len(strides[1]),
        duty_factor_r=duty[0], duty_factor_l=duty[1],
        double_support=double_support, flight=flight, phase=phase, threshold_n=thr,
        heel_strikes_r=tuple(t[hs[0]].tolist()), heel_strikes_l=tuple(t[hs[1]].tolist()),
    )


def stance_knee_peak(time, coords, grf, body_weight: float, t_start: float, *,
                     threshold_bw: float = CONTACT_THRESHOLD_BW) -> float:
    """deg: the largest knee angle of either leg while that leg's foot is on the ground, from t_start (s)
    on (OpenSim's knee_angle: 0 straight, > 0 bent backwards past straight); NaN without stance. The
    paper's walkers keep a straight stance knee; its Walk Fwd 2 flexes it."""
    t = np.asarray(time, float)
    q = np.asarray(coords, float)
    g = np.asarray(grf, float)
    thr = threshold_bw * float(body_weight)
    late = t >= t_start
    peaks = [q[late & contact(t, g[:, leg, 1], thr), i] for leg, i in enumerate(KNEES)]
    both = np.concatenate(peaks)
    return float(np.degrees(both.max())) if both.size else float("nan")


def cycle_curves(time, coords, grf_y_right, heel_strikes_right, n: int = 51, *,
                 body_weight: float | None = None) -> dict:
    """Mean right-leg gait-cycle curves, 0..100% of the cycle in n points (51: 2% steps).

    Cycles run between consecutive `heel_strikes_right` (s; pass GaitSummary.analysed_strikes_r).
    Signs as in the bundled reference curves (reflexcore/data/gait/): hip_deg flexion +, knee_deg flexion + (OpenSim
    knee_angle negated), ankle_deg dorsiflexion +, grf_y_bw = right vertical GRF / body weight
    (grf_y_right is taken as already in body weights when body_weight is None). Returns
    {'cycle_pct', 'hip_deg', 'knee_deg', 'ankle_deg', 'grf_y_bw': (n,), 'n_cycles': int};
    curves are NaN when there is no complete cycle."""
    t = np.asarray(time, dtype=float)
    q = np.asarray(coords, dtype=float)
    f = np.asarray(grf_y_right, dtype=float)
    if body_weight is not None:
        f = f / float(body_weight)
    signals = {
        "hip_deg": np.degrees(q[:, _I_HIP]),
        "knee_deg": -np.degrees(q[:, _I_KNEE]),
        "ankle_deg": np.degrees(q[:, _I_ANKLE]),
        "grf_y_bw": f,
    }
    pct = np.linspace(0.0, 100.0, n)
    hs = np.asarray(heel_strikes_right, dtype=float)
    out: dict = {"cycle_pct": pct}
    cycles = list(zip(hs[:-1], hs[1:]))
    for k, s in signals.items():
        if cycles:
            out[k] = np.mean([np.interp(a + pct / 100.0 * (b - a), t, s) for a, b in cycles], axis=0)
        else:
            out[k] = np.full(n, np.nan)
    out["n_cycles"] = len(cycles)
    return out


def load_reference(kind: str) -> dict[str, np.ndarray]:
    """Human mean cycle curves ('walk': Winter; 'run': Hamner & Delp 2013), 51 rows at 2% steps:
    {'cycle_pct', 'hip_deg', 'knee_deg', 'ankle_deg', 'grf_y_bw'} (signs as cycle_curves)."""
    if kind not in REFERENCE_FILES:
        raise ValueError(f"unknown reference {kind!r}; available: {', '.join(REFERENCE_FILES)}")
    path = REFERENCE_DIR / REFERENCE_FILES[kind]
    lines = [ln for ln in path.read_text(encoding="utf-8").splitlines() if ln.strip() and not ln.startswith("#")]
    header = lines[0].split(",")
    data = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
    return {h: data[:, i].copy() for i, h in enumerate(header)}


def max_xcorr(sim, ref, max_shift_pct: float = 20.0) -> tuple[float, float]:
    """Maximum Pearson R between two cycle curves over circular shifts of up to +-max_shift_pct %.

    Both curves span 0..100% inclusive with the last point duplicating the first (51 points ->
    50 unique, 2% per point); the last point is dropped. Returns (R, shift_pct): a POSITIVE
    shift means the simulated curve lags the reference (its events come later in the cycle):
    sim(p) ~ ref(p - shift). R is NaN if either curve is constant."""
    s = np.asarray(sim, dtype=float)[:-1]
    r = np.asarray(ref, dtype=float)[:-1]
    if s.shape != r.shape or s.size < 3:
        raise ValueError(f"curves must have the same length >= 4, got {len(s) + 1} and {len(r) + 1}")
    n = s.size
    if np.ptp(s) == 0 or np.ptp(r) == 0:
        return float("nan"), 0.0
    max_k = int(math.floor(max_shift_pct / 100.0 * n + 1e-9))
    best_r, best_k = -np.inf, 0
    for k in sorted(range(-max_k, max_k + 1), key=abs):  # ties go to the smallest shift
        rk = float(np.corrcoef(np.roll(s, -k), r)[0, 1])
        if rk > best_r + 1e-12:
            best_r, best_k = rk, k
    return best_r, best_k * 100.0 / n
