"""The one definition of the reflex network: 31 pathways, 71 parameters, bounds, delays.

Controller (Bunz et al. 2025, section 3), the same parameters on both legs:

    u_i = clip(c_i + sum_{j in R_i} [kL_ij (L_j / l_opt_j - 0.5) + kF_ij F_j / F_max_j], 0, 1)

with L_j and F_j delayed by the TARGET muscle's delay. The controller kernel, the preset files, the
optimiser vector and the UI sliders all read the tables below; none restates them.

Parameter vector order (71): targets in the paper's table order GLU, ILI, RF, HAM, BF, VAS, GAS, TA,
SOL; for each target `c.<T>`, then for each of its sources (homonymous first) `kL.<T>.<S>`,
`kF.<T>.<S>`.
"""
from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from .names import MUSCLE_BASES

# Paper muscle key -> OpenSim/model base name.
MUSCLE_KEYS: dict[str, str] = {
    "GLU": "glut_max",
    "ILI": "iliopsoas",
    "RF": "rect_fem",
    "HAM": "hamstrings",
    "BF": "bifemsh",
    "VAS": "vasti",
    "GAS": "gastroc",
    "TA": "tib_ant",
    "SOL": "soleus",
}
KEY_OF_BASE: dict[str, str] = {v: k for k, v in MUSCLE_KEYS.items()}
# Per-leg muscle index (into names.MUSCLE_BASES) of each paper key.
MUSCLE_INDEX: dict[str, int] = {k: MUSCLE_BASES.index(b) for k, b in MUSCLE_KEYS.items()}

# The paper's section 3 table: target -> sources, homonymous first.
SOURCES: dict[str, tuple[str, ...]] = {
    "GLU": ("GLU", "ILI", "RF"),
    "ILI": ("ILI", "GLU", "HAM"),
    "RF": ("RF", "GLU", "HAM", "BF", "GAS"),
    "HAM": ("HAM", "ILI", "RF", "VAS"),
    "BF": ("BF", "RF", "VAS"),
    "VAS": ("VAS", "HAM", "BF", "GAS"),
    "GAS": ("GAS", "RF", "VAS", "TA"),
    "TA": ("TA", "GAS", "SOL"),
    "SOL": ("SOL", "TA"),
}
TARGETS: tuple[str, ...] = tuple(SOURCES)

# Neural delay per target muscle (s). Stand-in: SCONE's H0918RS2v3 controller (Table S1 unavailable).
DELAY: dict[str, float] = {
    "GLU": 0.010, "ILI": 0.010,
    "HAM": 0.015, "RF": 0.015,
    "VAS": 0.020, "BF": 0.020,
    "GAS": 0.035, "SOL": 0.035, "TA": 0.035,
}

C_BOUND = 1.0  # |c| <= 1
K_BOUND = 2.0  # |kL|, |kF| <= 2


class ParameterError(ValueError):
    """A controller parameter is unknown, missing, non-finite or out of its allowed range."""


@dataclass(frozen=True)
class Pathway:
    """One reflex pathway: `source` muscle's delayed length and force drive `target`; delay in s."""
    target: str
    source: str
    kind: str  # 'homonymous' | 'antagonistic'
    delay: float


@dataclass(frozen=True)
class ParamSpec:
    """One of the 71 parameters: its name, vector index, kind ('c'|'kL'|'kF') and bounds."""
    name: str
    index: int
    kind: str
    target: str
    source: str | None
    lower: float
    upper: float
    pathway_index: int | None

    @property
    def reason(self) -> str:
        """Why the range is what it is, in words (used in error messages)."""
        if self.kind == "c":
            return "offsets must satisfy |c| <= 1"
        if self.kind == "kF":
            return "force gains must satisfy |kF| <= 2"
        if self.source == self.target:
            return "homonymous length gains must be >= 0"
        return "antagonistic length gains must be <= 0"


def _build() -> tuple[tuple[Pathway, ...], tuple[ParamSpec, ...]]:
    pathways: list[Pathway] = []
    params: list[ParamSpec] = []
    for t in TARGETS:
        params.append(ParamSpec(f"c.{t}", len(params), "c", t, None, -C_BOUND, C_BOUND, None))
        for s in SOURCES[t]:
            homo = s == t
            p = len(pathways)
            pathways.append(Pathway(t, s, "homonymous" if homo else "antagonistic", DELAY[t]))
            lo, hi = (0.0, K_BOUND) if homo else (-K_BOUND, 0.0)
            params.append(ParamSpec(f"kL.{t}.{s}", len(params), "kL", t, s, lo, hi, p))
            params.append(ParamSpec(f"kF.{t}.{s}", len(params), "kF", t, s, -K_BOUND, K_BOUND, p))
    return tuple(pathways), tuple(params)


PATHWAYS, PARAMS = _build()
PARAM_NAMES: tuple[str, ...] = tuple(p.name for p in PARAMS)
PARAM_INDEX: dict[str, int] = {p.name: p.index for p in PARAMS}
N_PATHWAYS = len(PATHWAYS)  # 31
N_PARAMS = len(PARAMS)  # 71
LOWER = np.array([p.lower for p in PARAMS], dtype=float)
UPPER = np.array([p.upper for p in PARAMS], dtype=float)

# Flat arrays for a compiled kernel (all indices int64; muscle indices are per-leg, MUSCLE_BASES order).
TARGET_INDEX = np.array([MUSCLE_INDEX[pw.target] for pw in PATHWAYS], dtype=np.int64)
SOURCE_INDEX = np.array([MUSCLE_INDEX[pw.source] for pw in PATHWAYS], dtype=np.int64)
KL_INDEX = np.array([PARAM_INDEX[f"kL.{pw.target}.{pw.source}"] for pw in PATHWAYS], dtype=np.int64)
KF_INDEX = np.array([PARAM_INDEX[f"kF.{pw.target}.{pw.source}"] for pw in PATHWAYS], dtype=np.int64)
C_INDEX = np.array([PARAM_INDEX[f"c.{KEY_OF_BASE[b]}"] for b in MUSCLE_BASES], dtype=np.int64)
TARGET_DELAY = np.array([DELAY[KEY_OF_BASE[b]] for b in MUSCLE_BASES], dtype=float)
PATHWAY_DELAY = np.array([pw.delay for pw in PATHWAYS], dtype=float)

for _a in (LOWER, UPPER, TARGET_INDEX, SOURCE_INDEX, KL_INDEX, KF_INDEX, C_INDEX, TARGET_DELAY, PATHWAY_DELAY):
    _a.setflags(write=False)


def fmt_number(v: float) -> str:
    """Short human form of a number for messages: 30 for 30.0, repr otherwise."""
    v = float(v)
    if math.isfinite(v) and v.is_integer() and abs(v) < 1e15:
        return str(int(v))
    return repr(v)


def short_repr(v, n: int = 60) -> str:
    """repr(v) on one line cut to n characters, so a message quoting a file's or a browser's value stays one
    short line (whitespace folded; an object whose repr fails shows its type)."""
    try:
        r = repr(v)
    except Exception:  # noqa: BLE001 - a value whose repr fails still gets a message
        r = f"<{type(v).__name__}>"
    r = " ".join(r.split())
    return r if len(r) <= n else r[:n - 3] + "..."


def short_list(items, limit: int = 240) -> str:
    """'a, b, c' of `items`, or as many as fit in `limit` characters then ', ... and K more', so a message
    listing the allowed names stays one short line however many there are."""
    items = [str(i) for i in items]
    for k in range(len(items), 0, -1):
        text = ", ".join(items[:k]) + (f", ... and {len(items) - k} more" if k < len(items) else "")
        if len(text) <= limit:
            return text
    return f"{len(items)} names"


def suggest(name: str, candidates, n: int = 3) -> str:
    """' (did you mean a, b?)' for close matches of `name` in `candidates`, or ''."""
    if len(name) > 200:  # no parameter or field name is that long
        return ""
    close = difflib.get_close_matches(name, list(candidates), n=n, cutoff=0.6)
    return f" (did you mean {', '.join(close)}?)" if close else ""


def spec(name: str) -> ParamSpec:
    """The ParamSpec of `name`; ParameterError with close names if unknown."""
    try:
        return PARAMS[PARAM_INDEX[name]]
    except KeyError:
        raise ParameterError(f"unknown parameter {short_repr(name)}{suggest(str(name), PARAM_NAMES)}") from None


def range_message(name: str, value: float) -> str | None:
    """None if `value` is allowed for `name`, else '<name> = <v> out of range [lo, hi] (reason)'."""
    sp = spec(name)
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        return f"{name} = {short_repr(value)} is not a number"
    try:
        v = float(value)
    except OverflowError:  # an integer beyond float range
        return f"{name} = {short_repr(value)} out of range [{fmt_number(sp.lower)}, {fmt_number(sp.upper)}]"
    if not math.isfinite(v):
        return f"{name} = {v!r} is not finite"
    if v < sp.lower or v > sp.upper:
        return (f"{name} = {fmt_number(v)} out of range [{fmt_number(sp.lower)}, {fmt_number(sp.upper)}]"
                f" ({sp.reason})")
    return None


def validate_value(name: str, value: float) -> float:
    """Return float(value) if allowed for parameter `name`, else raise ParameterError naming range."""
    msg = range_message(name, value)
    if msg:
        raise ParameterError(msg)
    return float(value)


def validate_vector(x) -> np.ndarray:
    """Check a (71,) vector (shape, finite, bounds); return it as float array or raise ParameterError."""
    a = np.asarray(x, dtype=float)
    if a.shape != (N_PARAMS,):
        raise ParameterError(f"parameter vector must have shape ({N_PARAMS},), got {a.shape}")
    for i, name in enumerate(PARAM_NAMES):
        validate_value(name, a[i])
    return a


def validate_rows(P) -> np.ndarray:
    """Check every row of (N, 71) parameters at once; raise the first bad row's validate_vector message."""
    a = np.asarray(P, dtype=float)
    if a.ndim != 2 or a.shape[1] != N_PARAMS:
        raise ParameterError(f"parameters must have shape (N, {N_PARAMS}), got {a.shape}")
    ok = np.isfinite(a) & (a >= LOWER) & (a <= UPPER)
    if not ok.all():
        validate_vector(a[int(np.flatnonzero(~ok.all(axis=1))[0])])
    return a


def clip_vector(x) -> np.ndarray:
    """Clip (..., 71) parameters into their bounds (a new array)."""
    return np.clip(np.asarray(x, dtype=float), LOWER, UPPER)


def vector_from_dict(d: Mapping[str, float], *, allow_missing: bool = False, default=None,
                     check_range: bool = True) -> np.ndarray:
    """(71,) vector from {name: value}. Unknown names always raise; missing names raise unless
    `allow_missing`, in which case they come from `default` (None -> 0, a (71,) vector, or a
    mapping). Values are range-checked unless `check_range=False` (non-finite always rejected)."""
    for name in d:
        if name not in PARAM_INDEX:
            raise ParameterError(f"unknown parameter {short_repr(name)}{suggest(str(name), PARAM_NAMES)}")
    if default is None:
        base = np.zeros(N_PARAMS)
    elif isinstance(default, Mapping):
        base = vector_from_dict(default, allow_missing=True, check_range=check_range)
    else:
        base = np.array(default, dtype=float)
        if base.shape != (N_PARAMS,):
            raise ParameterError(f"default vector must have shape ({N_PARAMS},), got {base.shape}")
    x = base.copy()
    for i, name in enumerate(PARAM_NAMES):
        if name in d:
            v = d[name]
            if check_range:
                x[i] = validate_value(name, v)
            else:
                msg = range_message(name, v)
                if msg and "out of range" not in msg:
                    raise ParameterError(msg)
                x[i] = float(v)
        elif not allow_missing:
            raise ParameterError(f"missing parameter {name!r}")
    return x


def dict_from_vector(x) -> dict[str, float]:
    """{name: float} in vector order from a (71,) vector (no range check)."""
    a = np.asarray(x, dtype=float)
    if a.shape != (N_PARAMS,):
        raise ParameterError(f"parameter vector must have shape ({N_PARAMS},), got {a.shape}")
    return {n: float(v) for n, v in zip(PARAM_NAMES, a)}


def delay_steps(dt: float) -> np.ndarray:
    """(9,) int delay in simulation steps per per-leg muscle (MUSCLE_BASES order): round(delay/dt),
    halves rounded up. The delay actually applied is steps*dt, exact to within half a step
    (dt/2); the kernel at step k reads the sensory value stored at step k - steps."""
    if not dt > 0:
        raise ValueError(f"dt must be > 0, got {dt}")
    return np.floor(TARGET_DELAY / dt + 0.5 + 1e-9).astype(np.int64)


def excitation_reference(params, L_norm, F_norm) -> np.ndarray:
    """Plain-numpy reference of the controller for one leg (tests check the compiled kernel by it).

    params (71,) or (..., 71); L_norm = L/l_opt and F_norm = F/F_max, (..., 9) in MUSCLE_BASES
    order, ALREADY delayed. Returns u (..., 9) in [0, 1], MUSCLE_BASES order."""
    p = np.asarray(params, dtype=float)
    L = np.asarray(L_norm, dtype=float)
    F = np.asarray(F_norm, dtype=float)
    shape = np.broadcast_shapes(p.shape[:-1], L.shape[:-1], F.shape[:-1])
    u = np.broadcast_to(p[..., C_INDEX], shape + (len(MUSCLE_BASES),)).copy()
    for k in range(N_PATHWAYS):
        t, s = TARGET_INDEX[k], SOURCE_INDEX[k]
        u[..., t] += p[..., KL_INDEX[k]] * (L[..., s] - 0.5) + p[..., KF_INDEX[k]] * F[..., s]
    return np.clip(u, 0.0, 1.0)
