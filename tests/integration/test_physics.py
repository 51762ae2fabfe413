"""Physics selection: presets name their contact, activation and start; bad names are refused by field."""
from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import pytest

from reflexcore.physics import LEGACY, PAPER, Physics, PhysicsError
from reflexcore.preset import PresetError, dumps_preset, load_preset, loads_preset, preset_path


def preset_text(physics_table: str) -> str:
    text = dumps_preset(load_preset("walk_fwd_mujoco"))
    start = text.index("[physics]")
    end = text.index("[init.positions]")
    return text[:start] + physics_table + "\n" + text[end:]


def test_shipped_presets_name_the_physics_they_were_found_on():
    """walk_fwd was found on the paper's physics, walk_fwd_mujoco on MuJoCo's contact (README, 'Gait presets')."""
    assert load_preset("walk_fwd_mujoco").physics == LEGACY and load_preset("walk_fwd").physics == PAPER
    for name in ("walk_fwd_mujoco", "walk_fwd"):
        assert "[physics]" in preset_path(name).read_text()


def test_physics_round_trips_and_defaults():
    p = dataclasses.replace(load_preset("walk_fwd_mujoco"), physics=PAPER)
    q = loads_preset(dumps_preset(p))
    assert q.physics == PAPER and q == p
    no_table = preset_text("")
    assert loads_preset(no_table).physics == LEGACY          # presets written before the table existed
    partial = loads_preset(preset_text('[physics]\ncontact = "mujoco"\n'))
    assert partial.physics == Physics(contact="mujoco")      # missing keys are the paper's


@pytest.mark.parametrize("table,field", [
    ('[physics]\ncontact = "ode"\n', "physics.contact = 'ode' unknown: one of hunt_crossley, mujoco"),
    ('[physics]\nactivation = 3\n', "physics.activation = 3 unknown: one of hyfydy, opensim"),
    ('[physics]\nstart = "warm"\n', "physics.start = 'warm' unknown: one of controller, relaxed"),
    ('[physics]\nfriction = "x"\n', "physics.friction is not a field"),
    ('[physics]\nlimits = "soft"\n', "physics.limits = 'soft' unknown: one of explicit, implicit"),
    ('[physics]\ncontact = "mujoco"\nlimits = "implicit"\n', "physics.limits = 'implicit' needs contact = 'hunt_crossley'"),
])
def test_bad_physics_in_a_preset_names_the_field(table, field, tmp_path):
    with pytest.raises(PresetError, match=field.replace("(", r"\(").replace(")", r"\)")):
        loads_preset(preset_text(table))
    f = tmp_path / "bad.toml"
    f.write_text(preset_text(table))
    r = subprocess.run([sys.executable, "-m", "app", "simulate", str(f), "--duration", "0.1"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and field.split(" ")[0] in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_physics_object_validates():
    with pytest.raises(PhysicsError, match="physics.contact"):
        Physics(contact="soft")
    with pytest.raises(PhysicsError, match=r"physics.start_mix = 1.5 out of range \[0, 1\]"):
        Physics(start_mix=1.5)
    with pytest.raises(PhysicsError, match="physics.start_mix applies to the controller start only"):
        Physics(start="relaxed", start_mix=0.5)


def test_a_mixed_start_round_trips_and_presets_without_it_read_as_before():
    """start_mix is written only where it is not 1 (SCONE's start), so earlier files stay as they are."""
    mixed = Physics(start_mix=0.25)
    p = dataclasses.replace(load_preset("walk_fwd_mujoco"), physics=mixed)
    text = dumps_preset(p)
    assert "start_mix = 0.25" in text and loads_preset(text).physics == mixed
    assert "start_mix" not in dumps_preset(dataclasses.replace(p, physics=PAPER)) and "start_mix" not in PAPER.to_dict()
    assert mixed.label == "custom (hunt_crossley, hyfydy, controller start x 0.25)"
    with pytest.raises(PresetError, match=r"physics.start_mix = 2 out of range \[0, 1\]"):
        loads_preset(preset_text('[physics]\nstart_mix = 2\n'))


def test_start_mix_on_the_command_line(tmp_path):
    """--start-mix implies the controller start; out of [0, 1], or with --start relaxed, it is refused (exit 2,
    one line); --start controller alone is SCONE's start unblended."""
    cmd = [sys.executable, "-m", "app", "simulate", "walk_fwd_mujoco", "--duration", "0.2", "--json"]
    a = json.loads(subprocess.run(cmd + ["--start-mix", "0.5"], capture_output=True, text=True, check=True).stdout)
    assert a["physics"] == {**LEGACY.to_dict(), "start": "controller", "start_mix": 0.5}
    for bad, msg in ((["--start-mix", "1.2"], "--start-mix: '1.2' out of range [0, 1]"),
                     (["--start-mix", "0.5", "--start", "relaxed"], "--start-mix applies to the controller start")):
        r = subprocess.run(cmd + bad, capture_output=True, text=True)
        assert r.returncode == 2 and msg in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_simulate_reports_and_overrides_the_physics():
    cmd = [sys.executable, "-m", "app", "simulate", "walk_fwd_mujoco", "--duration", "0.3", "--json"]
    a = json.loads(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout)
    b = json.loads(subprocess.run(cmd + ["--contact", "hunt_crossley", "--activation", "hyfydy", "--start", "controller"],
                                  capture_output=True, text=True, check=True).stdout)
    assert a["physics"] == LEGACY.to_dict() and b["physics"] == PAPER.to_dict()
    assert a["distance"] != b["distance"]


def test_a_new_search_runs_on_the_papers_physics_unless_told(tmp_path):
    """optimize from a legacy preset writes a preset found on the paper's physics; --contact etc. override."""
    base = [sys.executable, "-m", "app", "optimize", "walk_fwd_mujoco", "--generations", "1", "--popsize", "4",
            "--duration", "0.3", "--workers", "1"]
    ra = subprocess.run(base + ["--out", str(tmp_path / "a.toml")], capture_output=True, text=True, check=True)
    a = load_preset(tmp_path / "a.toml")
    assert a.physics == PAPER
    # the switch is said, with the options that would have kept the preset's physics
    note = [line for line in ra.stderr.splitlines() if line.startswith("note: the search runs on paper")]
    assert len(note) == 1 and "contact hunt_crossley (the preset's: mujoco)" in note[0]
    assert note[0].endswith("give --contact mujoco --activation opensim --start relaxed to search on the preset's")
    rb = subprocess.run(base + ["--out", str(tmp_path / "b.toml"), "--contact", "mujoco", "--activation", "opensim",
                                "--start", "relaxed"], capture_output=True, text=True, check=True)
    b = load_preset(tmp_path / "b.toml")
    assert b.physics == LEGACY and "note: the search runs on" not in rb.stderr
    cmd = b.meta["optimize"]["command"]
    assert "--contact mujoco" in cmd and "--activation opensim" in cmd and "--start relaxed" in cmd
    assert "--contact" not in a.meta["optimize"]["command"]
    assert not (a.params == b.params).all()      # the two physics scored the candidates differently


def test_implicit_limits_round_trip_and_presets_without_them_read_as_explicit(tmp_path):
    """limits is written only where implicit (every earlier preset reads as explicit, what it was found on); the
    label names it; --limits on the command line runs on it and `simulate --json` reports it."""
    imp = Physics(limits="implicit")
    p = dataclasses.replace(load_preset("walk_fwd_mujoco"), physics=imp)
    text = dumps_preset(p)
    assert 'limits = "implicit"' in text and loads_preset(text).physics == imp
    assert "limits" not in dumps_preset(load_preset("walk_fwd")) and load_preset("walk_fwd").physics.limits == "explicit"
    assert imp.label == "paper (hunt_crossley, hyfydy, controller start, implicit limits)"
    cmd = [sys.executable, "-m", "app", "simulate", "walk_fwd", "--duration", "0.5", "--json"]
    a = json.loads(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout)
    b = json.loads(subprocess.run(cmd + ["--limits", "implicit"], capture_output=True, text=True, check=True).stdout)
    assert a["physics"] == PAPER.to_dict() and b["physics"] == imp.to_dict()
    assert a["distance"] != b["distance"]  # walk_fwd's stance knee is in its limit
    r = subprocess.run(cmd + ["--limits", "implicit", "--contact", "mujoco"], capture_output=True, text=True)
    assert r.returncode == 2 and "physics.limits = 'implicit' needs contact = 'hunt_crossley'" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_a_pitch_assist_round_trips_is_refused_out_of_range_and_is_not_the_papers(tmp_path):
    """pitch_assist is written only where it is not 0 (every earlier preset reads as unassisted); the label calls
    it custom; --pitch-assist runs on it, the search note names it, and out of [0, 1000] it is one line, exit 2."""
    assisted = Physics(limits="implicit", pitch_assist=85.0)
    p = dataclasses.replace(load_preset("hop_fwd"), physics=assisted)
    text = dumps_preset(p)
    assert "pitch_assist = 85" in text and loads_preset(text).physics == assisted
    assert "pitch_assist" not in dumps_preset(load_preset("hop_fwd")) and load_preset("hop_fwd").physics.pitch_assist == 0
    assert assisted.label == "custom (hunt_crossley, hyfydy, controller start, implicit limits, pitch assist 85 N m s/rad)"
    with pytest.raises(PresetError, match=r"physics.pitch_assist = -1 out of range \[0, 1000\] N m s/rad"):
        loads_preset(preset_text('[physics]\npitch_assist = -1\n'))
    cmd = [sys.executable, "-m", "app", "simulate", "hop_fwd", "--duration", "1.0", "--json"]
    a = json.loads(subprocess.run(cmd, capture_output=True, text=True, check=True).stdout)
    b = json.loads(subprocess.run(cmd + ["--pitch-assist", "100"], capture_output=True, text=True, check=True).stdout)
    assert "pitch_assist" not in a["physics"] and b["physics"]["pitch_assist"] == 100.0
    assert a["distance"] != b["distance"]
    for bad in ("-3", "1e4", "nan"):
        r = subprocess.run(cmd + ["--pitch-assist", bad], capture_output=True, text=True)
        assert r.returncode == 2 and f"--pitch-assist: '{bad}' out of range [0, 1000] N m s/rad" in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
    f = tmp_path / "assisted.toml"
    f.write_text(text)
    r = subprocess.run([sys.executable, "-m", "app", "optimize", str(f), "--generations", "1", "--popsize", "4",
                        "--duration", "0.3", "--workers", "1", "--limits", "implicit", "--out", str(tmp_path / "o.toml")],
                       capture_output=True, text=True, check=True)
    note = [line for line in r.stderr.splitlines() if line.startswith("note: the search runs on")]
    assert len(note) == 1 and note[0].endswith("give --pitch-assist 85 to search on the preset's"), r.stderr
    assert load_preset(tmp_path / "o.toml").physics == Physics(limits="implicit")
