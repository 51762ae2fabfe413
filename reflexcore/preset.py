"""Presets: a gait's 71 reflex parameters, initial state and objective, stored as TOML in presets/.

File layout (units: degrees at this boundary, SI inside reflexcore):

    name = "walk_fwd"
    description = "..."
    [objective]        w_vel, v_tgt (only when sv = 0), sv, w_act, t_max
    [init.positions]   the 9 COORDS by OpenSim name: deg; pelvis_tx, pelvis_ty in m
    [init.velocities]  deg/s; pelvis_tx, pelvis_ty in m/s
    [params]           all 71 parameters by name, dotted names quoted: "kL.RF.HAM" = 0.1
    [meta]             optional free-form table (optimisation provenance)

Loading validates every field and reports the FIRST bad one with its path and allowed range.
"""
from __future__ import annotations

import dataclasses
import errno
import math
import os
import re
import stat
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import tomli_w

from . import pathway
from .names import COORDS, TRANSLATIONAL
from .pathway import PARAM_NAMES, fmt_number, short_list, short_repr, suggest
from .physics import LEGACY, Physics, PhysicsError, physics_from_table
from .atomic import atomic_write
from .paths import presets_dir


class PresetError(ValueError):
    """A preset (file, text or object) is missing, unreadable or has an invalid field."""


# Allowed initial positions (deg for angles, m for pelvis_tx/ty): (lower, upper, unit).
POSITION_RANGE: dict[str, tuple[float, float, str]] = {}
for _c in COORDS:
    if _c == "pelvis_tilt":
        POSITION_RANGE[_c] = (-90.0, 90.0, "deg")
    elif _c == "pelvis_tx":
        POSITION_RANGE[_c] = (-5.0, 5.0, "m")
    elif _c == "pelvis_ty":
        POSITION_RANGE[_c] = (0.5, 2.0, "m")
    elif _c.startswith("hip"):
        POSITION_RANGE[_c] = (-30.0, 120.0, "deg")
    elif _c.startswith("knee"):
        POSITION_RANGE[_c] = (-120.0, 10.0, "deg")
    elif _c.startswith("ankle"):
        POSITION_RANGE[_c] = (-60.0, 25.0, "deg")
ANGULAR_VELOCITY_MAX = 1000.0  # deg/s
LINEAR_VELOCITY_MAX = 10.0  # m/s
V_TGT_MAX = 10.0  # m/s
T_MAX_MAX = 600.0  # s

TOP_FIELDS = ("name", "description", "objective", "init", "params", "physics", "meta")
INIT_FIELDS = ("positions", "velocities")
OBJECTIVE_FIELDS = ("w_vel", "v_tgt", "sv", "w_act", "t_max")
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_\-]*$")
NAME_MAX = 64             # characters of a preset name (it is also a file name)
META_DEPTH_MAX = 32       # nesting levels of tables/arrays inside [meta]
PRESET_BYTES_MAX = 1 << 20  # a preset file is a few kB; refuse to read anything over 1 MiB
_BOM = "\ufeff"


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def _key(k: Any) -> str:
    """A field name as a message shows it: itself when short and printable, else a cut repr."""
    k = str(k)
    return k if len(k) <= 60 and k.isprintable() else short_repr(k)


def _check_name(name: Any) -> str:
    if not isinstance(name, str) or len(name) > NAME_MAX or not _NAME_RE.match(name):
        raise PresetError(f"name = {short_repr(name)} must be a string of 1 to {NAME_MAX} letters, digits, "
                          f"'_' or '-' (starting with a letter or digit)")
    return name


def _number(path: str, v: Any) -> float:
    """float(v), or PresetError if v is not a finite number."""
    if not _is_number(v):
        raise PresetError(f"{path} = {short_repr(v)} is not a number")
    try:
        f = float(v)
    except OverflowError:  # a TOML integer beyond float range
        raise PresetError(f"{path} = {short_repr(v)} is out of range (too large)") from None
    if not math.isfinite(f):
        raise PresetError(f"{path} = {f!r} is not finite")
    return f


def _table(path: str, v: Any) -> Mapping:
    if not isinstance(v, Mapping):
        raise PresetError(f"{path} must be a table, got {type(v).__name__}")
    return v


def _check_keys(path: str, table: Mapping, allowed) -> None:
    """PresetError for the first key of `table` not in `allowed` (with suggestions)."""
    for k in table:
        if k not in allowed:
            where = f"{path}.{_key(k)}" if path else _key(k)
            raise PresetError(f"unknown field {where}{suggest(str(k), allowed)}")


@dataclass
class Objective:
    """Objective weights (Bunz et al. 2025, section 4): J = w_vel J_vel + w_act J_act.

    sv: -1 maximise backward speed, 0 reach v_tgt (m/s, nonzero, |v_tgt| <= 10, only for sv = 0),
    +1 maximise forward speed; w_vel, w_act >= 0; t_max in (0, 600] s."""
    w_vel: float
    v_tgt: float | None
    sv: int
    w_act: float
    t_max: float

    def __post_init__(self) -> None:
        p = "objective"
        if not _is_number(self.sv) or self.sv not in (-1, 0, 1):
            raise PresetError(f"{p}.sv = {short_repr(self.sv)} not in {{-1, 0, 1}}")
        self.sv = int(self.sv)
        for name in ("w_vel", "w_act"):
            v = _number(f"{p}.{name}", getattr(self, name))
            if v < 0:
                raise PresetError(f"{p}.{name} = {fmt_number(v)} out of range [0, inf)")
            setattr(self, name, v)
        t = _number(f"{p}.t_max", self.t_max)
        if not 0 < t <= T_MAX_MAX:
            raise PresetError(f"{p}.t_max = {fmt_number(t)} out of range (0, {fmt_number(T_MAX_MAX)}] s")
        self.t_max = t
        if self.sv == 0:
            if self.v_tgt is None:
                raise PresetError(f"missing field {p}.v_tgt (required when sv = 0)")
            v = _number(f"{p}.v_tgt", self.v_tgt)
            if v == 0 or abs(v) > V_TGT_MAX:
                raise PresetError(f"{p}.v_tgt = {fmt_number(v)} out of range [-10, 10] m/s, nonzero")
            self.v_tgt = v
        elif self.v_tgt is not None:
            raise PresetError(f"{p}.v_tgt = {short_repr(self.v_tgt)} not allowed when sv = {self.sv} "
                              f"(only sv = 0 has a target speed; omit v_tgt)")

    def to_dict(self) -> dict:
        d = {"w_vel": self.w_vel, "v_tgt": self.v_tgt, "sv": self.sv, "w_act": self.w_act, "t_max": self.t_max}
        if self.v_tgt is None:
            del d["v_tgt"]
        return d


def _coords_table(path: str, table: Any, kind: str) -> dict[str, float]:
    """Validated {coord: value} in COORDS order; kind 'positions' (deg/m) or 'velocities' (deg/s, m/s)."""
    table = _table(path, table)
    _check_keys(path, table, COORDS)
    out: dict[str, float] = {}
    for c in COORDS:
        if c not in table:
            raise PresetError(f"missing field {path}.{c}")
        v = _number(f"{path}.{c}", table[c])
        if kind == "positions":
            lo, hi, unit = POSITION_RANGE[c]
        else:
            m, unit = (LINEAR_VELOCITY_MAX, "m/s") if c in TRANSLATIONAL else (ANGULAR_VELOCITY_MAX, "deg/s")
            lo, hi = -m, m
        if not lo <= v <= hi:
            raise PresetError(f"{path}.{c} = {fmt_number(v)} out of range [{fmt_number(lo)}, {fmt_number(hi)}] {unit}")
        out[c] = v
    return out


def _params_vector(path: str, params: Any) -> np.ndarray:
    """(71,) vector from a {name: value} table or a (71,) array, validated, first bad field reported."""
    if isinstance(params, Mapping):
        _check_keys(path, params, PARAM_NAMES)
        for k, v in params.items():  # file order: first bad value wins
            msg = pathway.range_message(k, v)
            if msg:
                raise PresetError(f"{path}.{msg}")
        missing = [n for n in PARAM_NAMES if n not in params]
        if missing:
            raise PresetError(f"missing field {path}.{missing[0]}"
                              + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""))
        return np.array([float(params[n]) for n in PARAM_NAMES])
    if isinstance(params, np.ndarray):
        if params.ndim != 1:
            raise PresetError(f"{path} must have shape ({len(PARAM_NAMES)},), got {params.shape}")
        params = params.tolist()
    if not isinstance(params, (list, tuple)):
        raise PresetError(f"{path} must be a table of the {len(PARAM_NAMES)} parameters by name or an array of "
                          f"{len(PARAM_NAMES)} numbers, got {type(params).__name__}")
    if len(params) != len(PARAM_NAMES):
        raise PresetError(f"{path} must have shape ({len(PARAM_NAMES)},), got ({len(params)},)")
    for n, v in zip(PARAM_NAMES, params):  # numbers only: false and "0.0" are refused as in the table form
        msg = pathway.range_message(n, v)
        if msg:
            raise PresetError(f"{path}.{msg}")
    return np.array([float(v) for v in params])


def _check_depth(path: str, v: Any) -> None:
    """PresetError if tables/arrays inside v nest deeper than META_DEPTH_MAX (checked without recursion)."""
    stack = [(v, 0)]
    while stack:
        x, d = stack.pop()
        if isinstance(x, Mapping):
            children = x.values()
        elif isinstance(x, (list, tuple)):
            children = x
        else:
            continue
        if d >= META_DEPTH_MAX:
            raise PresetError(f"{path} is nested deeper than {META_DEPTH_MAX} levels")
        stack.extend((c, d + 1) for c in children)


@dataclass(eq=False)
class Preset:
    """A gait preset. params (71,) in pathway.PARAM_NAMES order; init_positions in deg (m for
    pelvis_tx/ty) and init_velocities in deg/s (m/s), keyed by OpenSim coordinate name."""
    name: str
    description: str
    params: np.ndarray
    init_positions: dict[str, float]
    init_velocities: dict[str, float]
    objective: Objective
    meta: dict = field(default_factory=dict)
    physics: Physics = LEGACY  # what the preset was found on; a file without [physics] means LEGACY

    def __post_init__(self) -> None:
        _check_name(self.name)
        if not isinstance(self.description, str):
            raise PresetError(f"description = {short_repr(self.description)} must be a string")
        if isinstance(self.objective, Mapping):
            self.objective = _objective_from_table(self.objective)
        if not isinstance(self.objective, Objective):
            raise PresetError("objective must be an Objective or a table")
        self.init_positions = _coords_table("init.positions", self.init_positions, "positions")
        self.init_velocities = _coords_table("init.velocities", self.init_velocities, "velocities")
        self.params = _params_vector("params", self.params)
        _check_depth("meta", _table("meta", self.meta))
        self.meta = dict(self.meta)
        if not isinstance(self.physics, Physics):
            raise PresetError("physics must be a reflexcore.physics.Physics")

    def qpos_si(self) -> np.ndarray:
        """(9,) initial coordinates in COORDS order: rad, and m for pelvis_tx/ty."""
        return np.array([v if c in TRANSLATIONAL else math.radians(v) for c, v in self.init_positions.items()])

    def qvel_si(self) -> np.ndarray:
        """(9,) initial velocities in COORDS order: rad/s, and m/s for pelvis_tx/ty."""
        return np.array([v if c in TRANSLATIONAL else math.radians(v) for c, v in self.init_velocities.items()])

    def param_dict(self) -> dict[str, float]:
        return pathway.dict_from_vector(self.params)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Preset):
            return NotImplemented
        return (self.name == other.name and self.description == other.description
                and np.array_equal(self.params, other.params)
                and self.init_positions == other.init_positions and self.init_velocities == other.init_velocities
                and self.objective == other.objective and _same(self.meta, other.meta) and self.physics == other.physics)


def _same(a: Any, b: Any) -> bool:
    """Equality of meta values in which NaN equals NaN (TOML keeps a NaN, so a saved and reloaded preset
    is the same preset); nesting is at most META_DEPTH_MAX deep."""
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b


def keep_earlier(meta: Mapping, key: str) -> dict:
    """A copy of a preset's meta with its entry `key` (a search's provenance), if any, moved to key_1 (then
    _2, ...): a search from a searched preset records the whole chain that made it, not only its own link."""
    meta = dict(meta)
    if key in meta:
        meta[next(f"{key}_{i}" for i in range(1, 1000) if f"{key}_{i}" not in meta)] = meta.pop(key)
    return meta


def objective_for(preset: "Preset", t_max: float | None) -> Objective:
    """The preset's objective, with t_max replaced (s) when given: the one way a run shortens or
    lengthens a preset's objective (quick searches, stages, probes); validated like any objective."""
    if t_max is None:
        return preset.objective
    return dataclasses.replace(preset.objective, t_max=float(t_max))


def _objective_from_table(t: Any) -> Objective:
    t = _table("objective", t)
    _check_keys("objective", t, OBJECTIVE_FIELDS)
    for k in ("w_vel", "sv", "w_act", "t_max"):
        if k not in t:
            raise PresetError(f"missing field objective.{k}")
    return Objective(w_vel=t["w_vel"], v_tgt=t.get("v_tgt"), sv=t["sv"], w_act=t["w_act"], t_max=t["t_max"])


def preset_from_data(data: Mapping) -> Preset:
    """Preset from a parsed TOML document (dict); PresetError for the first bad field."""
    _check_keys("", data, TOP_FIELDS)
    for k in ("name", "description", "objective", "init", "params"):
        if k not in data:
            raise PresetError(f"missing field {k}")
    name, description = _check_name(data["name"]), data["description"]
    if not isinstance(description, str):
        raise PresetError(f"description = {short_repr(description)} must be a string")
    objective = _objective_from_table(data["objective"])
    init = _table("init", data["init"])
    _check_keys("init", init, INIT_FIELDS)
    for k in INIT_FIELDS:
        if k not in init:
            raise PresetError(f"missing field init.{k}")
    try:
        physics = physics_from_table(data["physics"]) if "physics" in data else LEGACY
    except PhysicsError as e:  # its message may quote a key or value from the file: kept to one line
        raise PresetError("".join(c if c.isprintable() else repr(c)[1:-1] for c in str(e))[:300]) from None
    return Preset(name=name, description=description, params=data["params"],
                  init_positions=init["positions"], init_velocities=init["velocities"],
                  objective=objective, meta=data.get("meta", {}), physics=physics)


def loads_preset(text: str, source: str = "<string>") -> Preset:
    """Parse and validate preset TOML text; errors are prefixed with `source`."""
    if text.startswith(_BOM):
        raise PresetError(f"{source}: starts with a UTF-8 byte-order mark, which TOML does not allow; "
                          f"save the file as UTF-8 without BOM")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise PresetError(f"{source}: invalid TOML: {e}") from None
    except RecursionError:
        raise PresetError(f"{source}: invalid preset: arrays or tables nested too deeply") from None
    except ValueError as e:  # e.g. an integer literal beyond Python's digit limit
        raise PresetError(f"{source}: invalid TOML: {str(e).splitlines()[0][:100] if str(e) else 'bad value'}") from None
    try:
        return preset_from_data(data)
    except PresetError as e:
        raise PresetError(f"{source}: {e}") from None


def _toml_value(v: Any) -> Any:
    """Plain-Python copy of a meta value (numpy scalars/arrays converted); PresetError on None."""
    if v is None:
        raise PresetError("meta values cannot be None (TOML has no null)")
    if isinstance(v, np.ndarray):
        return [_toml_value(x) for x in v.tolist()]
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, Mapping):
        return {str(k): _toml_value(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_toml_value(x) for x in v]
    return v


def _f(v: float) -> str:
    return repr(float(v))


def dumps_preset(preset: Preset) -> str:
    """TOML text of `preset`; loads_preset(dumps_preset(p)) == p exactly (floats written by repr)."""
    lines = [
        "# reflexgait preset. init.positions: deg (pelvis_tx, pelvis_ty: m); init.velocities: deg/s (m/s).",
        "# params: the 71 reflex parameters of reflexcore.pathway; c offsets |c| <= 1, gains |k| <= 2,",
        "# homonymous kL >= 0, antagonistic kL <= 0.",
        tomli_w.dumps({"name": preset.name}).rstrip("\n"),
        tomli_w.dumps({"description": preset.description}).rstrip("\n"),
        "",
        "[objective]",
    ]
    for k, v in preset.objective.to_dict().items():
        lines.append(f"{k} = {v}" if k == "sv" else f"{k} = {_f(v)}")
    lines += ["", "[physics]  # contact, activation dynamics and muscle start it was found on (reflexcore.physics)"]
    lines += [f'{k} = "{v}"' if isinstance(v, str) else f"{k} = {_f(v)}" for k, v in preset.physics.to_dict().items()]
    for table, values in (("positions", preset.init_positions), ("velocities", preset.init_velocities)):
        lines += ["", f"[init.{table}]"] + [f"{c} = {_f(values[c])}" for c in COORDS]
    lines += ["", "[params]"]
    for t in pathway.TARGETS:
        lines.append(f"# {t} <- {', '.join(pathway.SOURCES[t])}")
        names = [f"c.{t}"] + [f"{g}.{t}.{s}" for s in pathway.SOURCES[t] for g in ("kL", "kF")]
        lines += [f'"{n}" = {_f(preset.params[pathway.PARAM_INDEX[n]])}' for n in names]
    text = "\n".join(lines) + "\n"
    if preset.meta:
        try:
            text += "\n" + tomli_w.dumps({"meta": _toml_value(preset.meta)})
        except (TypeError, ValueError) as e:
            raise PresetError(f"meta is not TOML-serialisable: {e}") from None
    return text


def list_presets() -> list[str]:
    """Names (file stems) of the presets in reflexcore.paths.presets_dir(), sorted."""
    try:
        d = presets_dir()
    except FileNotFoundError:
        return []
    return sorted(p.stem for p in d.glob("*.toml"))


def preset_path(name: str) -> Path:
    """Path of the bundled preset `name` (whether or not it exists)."""
    return presets_dir() / f"{name}.toml"


def _is_path(x: str | os.PathLike) -> bool:
    if isinstance(x, os.PathLike):
        return True
    return "/" in x or os.sep in x or x.endswith(".toml")


def _show(path: str) -> str:
    """A path as a one-line message shows it."""
    return path if path.isprintable() and len(path) <= 300 else short_repr(path, 300)


def _read_preset_file(path: Path, source: str) -> str:
    """The text of a preset file; PresetError saying what the path is when it is not a readable file."""
    try:
        st = path.stat()
    except OSError as e:
        if e.errno == errno.ELOOP:
            raise PresetError(f"{source}: is a symbolic link loop, not a preset file") from None
        if e.errno in (errno.ENOENT, errno.ENOTDIR):
            raise PresetError(f"{source}: no such preset file") from None
        raise PresetError(f"{source}: cannot read: {e.strerror}") from None
    if stat.S_ISDIR(st.st_mode):
        raise PresetError(f"{source}: is a folder, not a preset file")
    if not stat.S_ISREG(st.st_mode):
        raise PresetError(f"{source}: is not a regular file (a device, pipe or socket), not a preset file")
    if st.st_size > PRESET_BYTES_MAX:
        raise PresetError(f"{source}: is {st.st_size} bytes; a preset file is at most {PRESET_BYTES_MAX} bytes")
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise PresetError(f"{source}: cannot read: {e.strerror}") from None
    if raw.startswith(b"\xef\xbb\xbf"):
        raise PresetError(f"{source}: starts with a UTF-8 byte-order mark, which TOML does not allow; "
                          f"save the file as UTF-8 without BOM")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise PresetError(f"{source}: is not UTF-8 text (byte {e.start})") from None


def resolve_preset(name_or_path: str | os.PathLike) -> tuple[Path, str]:
    """(file, source label) of a preset given by bare name or by path; PresetError for an unknown name."""
    if isinstance(name_or_path, str) and "\x00" in name_or_path:
        raise PresetError(f"preset {short_repr(name_or_path)}: a name or path cannot contain NUL")
    if _is_path(name_or_path):
        return Path(name_or_path), _show(str(name_or_path))
    name = str(name_or_path)
    path = preset_path(name) if len(name) <= NAME_MAX and _NAME_RE.match(name) else None
    if path is None or not path.exists():
        avail = list_presets()
        raise PresetError(f"unknown preset {short_repr(name)}{suggest(name, avail)}; available: "
                          + (short_list(avail) if avail else "(none)"))
    return path, path.name


def load_preset(name_or_path: str | os.PathLike) -> Preset:
    """Load a preset by bare name (presets_dir()/<name>.toml) or by file path; PresetError if it
    is missing or invalid (unknown names list the available presets)."""
    path, source = resolve_preset(name_or_path)
    return loads_preset(_read_preset_file(path, source), source=source)


def save_preset(preset: Preset, path: str | os.PathLike | None = None) -> Path:
    """Write `preset` atomically (temp file in the same folder + os.replace). Default path:
    presets_dir()/<name>.toml. Returns the path written."""
    path = Path(path) if path is not None else preset_path(preset.name)
    text = dumps_preset(preset)
    loads_preset(text, source=str(path))  # never write a file that would not load back
    return atomic_write(path, text)
