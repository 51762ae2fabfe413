"""Our Hunt-Crossley sphere contact (reflexcore.contact.sphere_force) against OpenSim's own
HuntCrossleyForce on SCONE's H0918v3.osim.

The oracle: one OpenSim state per case in which only the heel_r sphere touches the platform; OpenSim
evaluates its HuntCrossleyForce (Simbody's) on that state, and we read the force on calcn_r from
`getRecordValues`. The depth, penetration rate and slip fed to our formula are measured on that
same state at the point where Simbody applies the force (the middle of the overlap, checked below),
on the sphere's body, with the ankle and pelvis rotating so that point's velocity differs from the
sphere centre's.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import opensim as osim
import pytest

from reflexcore.contact import ContactParams, sphere_force
from reflexcore.model import contact_params

OSIM = Path(__file__).parents[2] / "models/source/H0918v3.osim"
RTOL, ATOL = 1e-3, 1e-6  # relative agreement; absolute floor (N) for forces that are ~0
DEPTHS = np.linspace(0.0, 0.010, 5)            # m
RATES = np.linspace(-0.5, 0.5, 5)              # m/s, > 0 going deeper
SLIPS = np.array([-1.0, -0.5, -0.15, -0.05, 0.0, 0.05, 0.1, 0.5, 1.0])  # m/s along +x
# Rotation speeds (rad/s) during every case: the contact point then moves unlike the sphere centre.
SPIN = {"ankle_angle_r": 3.0, "pelvis_tilt": -1.0}
# A pose with the right toe 50 mm above the heel and the left foot well clear of the floor.
POSE = {"ankle_angle_r": 0.3, "hip_flexion_l": 0.8, "knee_angle_l": -1.2}


def _vec(v) -> np.ndarray:
    return np.array([v.get(i) for i in range(3)])


class HeelRig:
    """H0918v3.osim posed so that only heel_r can touch the floor; sets a contact state and reads
    OpenSim's force and the kinematics of the contact point."""

    def __init__(self) -> None:
        osim.Logger.setLevelString("error")
        self.model = osim.Model(str(OSIM))
        self.state = self.model.initSystem()
        self.coords = self.model.getCoordinateSet()
        geoms = self.model.getContactGeometrySet()
        self.sphere = osim.ContactSphere.safeDownCast(geoms.get("heel_r"))
        self.others = [osim.ContactSphere.safeDownCast(geoms.get(n)) for n in ("toe_r", "heel_l", "toe_l")]
        self.calcn = self.sphere.getFrame()
        self.ground = self.model.getGround()
        self.force_r = osim.HuntCrossleyForce.safeDownCast(self.model.getForceSet().get("foot_r"))
        self.force_l = osim.HuntCrossleyForce.safeDownCast(self.model.getForceSet().get("foot_l"))
        labels = self.force_r.getRecordLabels()
        self.labels = [labels.get(i) for i in range(labels.getSize())]
        for name, q in POSE.items():
            self.coords.get(name).setValue(self.state, q, False)
        self.radius = self.sphere.getRadius()

    def _center(self, sphere) -> np.ndarray:
        self.model.realizePosition(self.state)
        return _vec(sphere.getFrame().findStationLocationInGround(self.state, sphere.get_location()))

    def _point_velocity(self, point) -> np.ndarray:
        """Ground velocity (m/s) of the station of calcn_r now at ground point `point`."""
        self.model.realizeVelocity(self.state)
        station = self.ground.findStationLocationInAnotherFrame(self.state, osim.Vec3(*point), self.calcn)
        return _vec(self.calcn.findStationVelocityInGround(self.state, station))

    def contact_point(self) -> tuple[float, np.ndarray]:
        """Depth (m) of heel_r below the floor y = 0 and the middle of the overlap (ground point)."""
        c = self._center(self.sphere)
        depth = self.radius - c[1]
        return depth, np.array([c[0], -0.5 * depth, c[2]])

    def set_case(self, depth: float, rate: float, slip: float, spin: dict = SPIN) -> None:
        """Pose pelvis_ty for `depth` and solve pelvis_tx/ty speeds so that the contact point moves
        at (slip, -rate) while `spin` rotates the ankle and pelvis (speeds enter linearly)."""
        ty = self.coords.get("pelvis_ty")
        for _ in range(2):  # pelvis_ty moves the sphere vertically; the second pass only confirms
            d, _ = self.contact_point()
            ty.setValue(self.state, ty.getValue(self.state) + d - depth, False)
        _, p = self.contact_point()
        speeds = ("pelvis_tx", "pelvis_ty")
        for name in (*speeds, *SPIN, *spin):
            self.coords.get(name).setSpeedValue(self.state, 0.0)
        cols = []
        for name in speeds:  # velocity of the point per unit speed, all other speeds zero
            self.coords.get(name).setSpeedValue(self.state, 1.0)
            cols.append(self._point_velocity(p)[:2])
            self.coords.get(name).setSpeedValue(self.state, 0.0)
        for name, w in spin.items():
            self.coords.get(name).setSpeedValue(self.state, w)
        v_spin = self._point_velocity(p)[:2]
        u = np.linalg.solve(np.column_stack(cols), np.array([slip, -rate]) - v_spin)
        for name, value in zip(speeds, u):
            self.coords.get(name).setSpeedValue(self.state, float(value))

    def measure(self) -> dict:
        """Kinematics of the contact point and OpenSim's records on the current state."""
        depth, p = self.contact_point()
        v = self._point_velocity(p)
        self.model.realizeDynamics(self.state)
        rec = self.force_r.getRecordValues(self.state)
        rec = np.array([rec.get(i) for i in range(rec.getSize())]).reshape(-1, 6)
        rec_l = self.force_l.getRecordValues(self.state)
        origin = _vec(self.calcn.getPositionInGround(self.state))
        center_v = _vec(self.calcn.findStationVelocityInGround(self.state, self.sphere.get_location()))
        lowest_v = self._point_velocity(p - [0.0, 0.5 * depth, 0.0])
        return {"depth": depth, "rate": -v[1], "slip": v[0], "v_z": v[2], "point": p, "origin": origin,
                "center_slip": center_v[0], "lowest_slip": lowest_v[0], "records": rec,
                "records_l": np.array([rec_l.get(i) for i in range(rec_l.getSize())]),
                "others_height": min(self._center(s)[1] for s in self.others) - self.radius}

    def evaluate(self, depth: float, rate: float, slip: float, spin: dict = SPIN) -> dict:
        self.set_case(depth, rate, slip, spin)
        return self.measure()


@pytest.fixture(scope="module")
def rig() -> HeelRig:
    return HeelRig()


@pytest.fixture(scope="module")
def sweep(rig):
    """OpenSim's force on calcn_r for the DEPTHS x RATES x SLIPS grid; arrays of shape (n,)."""
    rows = [rig.evaluate(d, r, s) for d in DEPTHS for r in RATES for s in SLIPS]
    out = {k: np.array([row[k] for row in rows]) for k in rows[0]}
    out["target"] = np.array([(d, r, s) for d in DEPTHS for r in RATES for s in SLIPS])
    calcn = out["records"][:, 1]  # rows: ground, calcn_r (heel_r), calcn_r (toe_r)
    out["friction"], out["normal"] = calcn[:, 0], calcn[:, 1]
    return out


def _rel_err(ours, theirs) -> np.ndarray:
    return np.abs(ours - theirs) / np.maximum(np.abs(theirs), ATOL / RTOL)


def _agrees(ours, theirs) -> np.ndarray:
    return np.abs(ours - theirs) <= RTOL * np.abs(theirs) + ATOL


def test_constants_match_the_osim(rig):
    """Our default constants and the MJCF's are OpenSim's (combined stiffness of two equal materials
    s = 5e6: k = s / 2^1.5)."""
    for p in (contact_params(), ContactParams()):
        for f in (rig.force_r, rig.force_l):
            assert p.stiffness == pytest.approx(f.getStiffness() / 2 ** 1.5, rel=1e-9)
            assert p.dissipation == pytest.approx(f.getDissipation(), rel=1e-12)
            assert p.static_friction == pytest.approx(f.getStaticFriction(), rel=1e-12)
            assert p.dynamic_friction == pytest.approx(f.getDynamicFriction(), rel=1e-12)
            assert p.viscous_friction == pytest.approx(f.getViscousFriction(), rel=1e-12)
            assert p.transition_velocity == pytest.approx(f.getTransitionVelocity(), rel=1e-12)
        assert p.radius == pytest.approx(rig.radius, rel=1e-12)


def test_rig_touches_with_one_sphere_at_the_chosen_kinematics(sweep):
    """Every case realises its target depth, rate and slip, in plane, with the other spheres clear."""
    got = np.column_stack([sweep["depth"], sweep["rate"], sweep["slip"]])
    np.testing.assert_allclose(got, sweep["target"], rtol=0, atol=1e-9)
    assert np.all(np.abs(sweep["v_z"]) < 1e-9)
    assert np.all(sweep["others_height"] > 0.02)
    # The spin (2 rad/s net) makes the contact point slip unlike the sphere centre (by 0.05-0.06 m/s).
    assert np.all(np.abs(sweep["center_slip"] - sweep["slip"]) > 0.04)


def test_opensim_record_conventions(rig, sweep):
    """OpenSim records, per geometry, the force on its body in ground (N, y up, x forward): the foot gets
    +y (up) and friction against the slip; the platform gets the opposite; heel_r and toe_r on the same
    body report the same (total) body force; no z force; foot_l records nothing."""
    assert rig.labels == [f"foot_r.{body}.{kind}.{axis}" for body in ("ground", "calcn_r", "calcn_r")
                          for kind in ("force", "torque") for axis in "XYZ"]
    rec = sweep["records"]
    np.testing.assert_allclose(rec[:, 0, :3], -rec[:, 1, :3], atol=1e-9)
    np.testing.assert_array_equal(rec[:, 1], rec[:, 2])
    assert np.all(rec[:, 1, 2] == 0.0)
    assert np.all(sweep["normal"] >= 0.0)
    moving = (np.abs(sweep["slip"]) > 1e-6) & (sweep["normal"] > 1e-3)
    assert moving.sum() > 100
    assert np.all(np.sign(sweep["friction"][moving]) == -np.sign(sweep["slip"][moving]))
    assert np.all(sweep["records_l"] == 0.0)


def test_force_acts_at_mid_overlap(sweep):
    """The torque about calcn_r's origin puts OpenSim's point of application below the sphere centre at
    half the depth (equal stiffnesses), the point whose velocity our slip and rate use."""
    rec = sweep["records"][:, 1]
    f, tau = rec[:, :3], rec[:, 3:]
    use = np.abs(f[:, 0]) > 1.0
    assert use.sum() > 100
    r_x = sweep["point"][use, 0] - sweep["origin"][use, 0]
    y = sweep["origin"][use, 1] + (r_x * f[use, 1] - tau[use, 2]) / f[use, 0]
    np.testing.assert_allclose(y, -0.5 * sweep["depth"][use], rtol=0, atol=1e-9)


def test_sphere_force_matches_opensim(sweep):
    """Normal and friction of sphere_force at the measured kinematics equal OpenSim's to 0.1 %."""
    fn, ft = sphere_force(sweep["depth"], sweep["rate"], sweep["slip"], contact_params())
    err_n, err_t = _rel_err(fn, sweep["normal"]), _rel_err(ft, sweep["friction"])
    bad = ~(_agrees(fn, sweep["normal"]) & _agrees(ft, sweep["friction"]))
    assert not bad.any(), (f"{bad.sum()} cases disagree; first (depth, rate, slip) = {sweep['target'][bad][0]}; "
                           f"max rel err normal {err_n.max():.2e}, friction {err_t.max():.2e}")
    # The grid really exercises the formula: contact, damping and every friction regime.
    assert (sweep["normal"] > 10.0).sum() > 150 and sweep["normal"].max() > 300.0
    stick = (np.abs(sweep["slip"]) < 0.15) & (np.abs(sweep["slip"]) > 0) & (sweep["normal"] > 10.0)
    assert stick.sum() >= 40


def test_damping_stronger_than_the_spring_gives_zero_force(rig):
    """Below a penetration rate of -1/(1.5 c) the force is zero in OpenSim and ours; just above it, not."""
    c = ContactParams().dissipation
    limit = -1.0 / (1.5 * c)
    for depth in (0.002, 0.006, 0.010):
        for rate, positive in ((limit + 0.02, True), (limit - 0.02, False), (-1.0, False), (-2.0, False)):
            for slip in (-0.5, 0.0, 0.08):
                m = rig.evaluate(depth, rate, slip)
                f = m["records"][1]
                fn, ft = sphere_force(m["depth"], m["rate"], m["slip"])
                assert (f[1] > 0.0) == positive, (depth, rate, slip, f[:2])
                assert bool(_agrees(fn, f[1]) and _agrees(ft, f[0])), (depth, rate, slip, (fn, ft), f[:2])
                if not positive:
                    assert f[0] == 0.0 and f[1] == 0.0 and fn == 0.0 and ft == 0.0


def test_no_slip_gives_no_friction(rig):
    """A contact point at exactly zero slip (pure vertical motion, no spin) gets no friction from either
    (OpenSim's ~1e-13 N: the platform's orientation -1.5707963267949 is -pi/2 to 3.5e-15 rad only, so part of
    the vertical velocity counts as slip)."""
    for depth in (0.003, 0.008):
        for rate in (-0.4, 0.0, 0.4):
            m = rig.evaluate(depth, rate, 0.0, spin={})
            assert m["slip"] == 0.0 and m["center_slip"] == 0.0
            fn, ft = sphere_force(m["depth"], m["rate"], m["slip"])
            f = m["records"][1]
            assert abs(f[0]) < 1e-9 and ft == 0.0
            assert f[1] > 0.0 and bool(_agrees(fn, f[1]))


@pytest.mark.parametrize("wrong", [
    {"transition_velocity": 0.1},
    {"stiffness": 5e6},                  # the material stiffness, not the combined one
    {"stiffness": 5e6 / 2},
    {"dynamic_friction": 0.9},
    {"dissipation": 1.2},
])
def test_wrong_constants_disagree_with_opensim(sweep, wrong):
    """The comparison is sharp: a plausible wrong constant misses OpenSim by more than 1 % somewhere."""
    fn, ft = sphere_force(sweep["depth"], sweep["rate"], sweep["slip"], ContactParams(**wrong))
    n_big, t_big = sweep["normal"] > 1.0, np.abs(sweep["friction"]) > 1.0
    worst = max(_rel_err(fn, sweep["normal"])[n_big].max(), _rel_err(ft, sweep["friction"])[t_big].max())
    assert worst > 0.01


@pytest.mark.parametrize("where", ["center", "lowest point"])
def test_slip_of_another_point_disagrees_with_opensim(sweep, where):
    """Measuring the slip at the sphere centre, or at its lowest point, instead of mid-overlap misses
    OpenSim's friction by more than 1 % somewhere (the spin separates their velocities)."""
    slip = sweep["center_slip"] if where == "center" else sweep["lowest_slip"]
    _, ft = sphere_force(sweep["depth"], sweep["rate"], slip)
    big = np.abs(sweep["friction"]) > 1.0
    assert _rel_err(ft, sweep["friction"])[big].max() > 0.01
