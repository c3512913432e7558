"""Tests for qmadrc.requirements against hand-computed numbers.

Every expected value below is worked out by hand (or from a closed form) from the definitions
in the module docstring (Simulink Design Optimization signed-distance semantics: the largest
distance of the signal above an upper bound / below a lower bound over a segment, > 0
violates, <= 0 holds). Tests of the normalised semantics (ours) say so.
"""

import math

import numpy as np
import pytest

from qmadrc.errors import ScenarioError, ScenarioWarning
from qmadrc.metrics import METRIC_NAMES
from qmadrc.requirements import CHANNELS, PRESETS, Requirements, Segment
from qmadrc.scenario import paper

NMET = len(METRIC_NAMES)
DEG = math.pi / 180.0


# --------------------------------------------------------------------------
# 1. Segment.distance
# --------------------------------------------------------------------------

T5 = np.array([0.0, 0.5, 1.0, 1.5, 2.0])


def flat_upper(level=1.0, t0=0.0, t1=2.0, **kw):
    return Segment("flat", "z", "upper", t0, level, t1, level, **kw)


class TestSegmentDistance:
    def test_flat_upper_inside(self):
        Y = np.array([[0.2, 0.5, 0.8, 0.6, 0.1]])
        assert flat_upper().distance(T5, Y) == pytest.approx([-0.2], abs=1e-12)

    def test_flat_upper_touching(self):
        Y = np.array([[0.2, 0.5, 1.0, 0.6, 0.1]])
        assert flat_upper().distance(T5, Y) == pytest.approx([0.0], abs=1e-12)

    def test_flat_upper_outside(self):
        Y = np.array([[0.2, 1.3, 0.8, 0.6, 0.1]])
        assert flat_upper().distance(T5, Y) == pytest.approx([0.3], abs=1e-12)

    def test_peak_at_window_edge_counts(self):
        # The peak sits exactly at t1 = 2.
        Y = np.array([[0.0, 0.0, 0.0, 0.0, 1.25]])
        assert flat_upper().distance(T5, Y) == pytest.approx([0.25], abs=1e-12)

    def test_sloped_upper(self):
        # b(t) = t on [0, 2]; y = 1.5: y - b is largest at t = 0 -> 1.5.
        seg = Segment("slope", "z", "upper", 0.0, 0.0, 2.0, 2.0)
        Y = np.full((1, 5), 1.5)
        assert seg.distance(T5, Y) == pytest.approx([1.5], abs=1e-12)

    def test_sloped_upper_midwindow(self):
        # b(t) = t on [0, 2]; y = [0, 0.5, 1.4, 1.5, 2.0]: y - b = [0, 0, 0.4, 0, 0] -> 0.4 at t = 1.
        seg = Segment("slope", "z", "upper", 0.0, 0.0, 2.0, 2.0)
        Y = np.array([[0.0, 0.5, 1.4, 1.5, 2.0]])
        assert seg.distance(T5, Y) == pytest.approx([0.4], abs=1e-12)

    def test_sloped_lower(self):
        # Lower bound b(t) = 1 - t/2 on [0, 2]: b = [1, .75, .5, .25, 0]; y = 0.6:
        # b - y = [0.4, 0.15, -0.1, -0.35, -0.6] -> 0.4.
        seg = Segment("slope", "z", "lower", 0.0, 1.0, 2.0, 0.0)
        Y = np.full((1, 5), 0.6)
        assert seg.distance(T5, Y) == pytest.approx([0.4], abs=1e-12)

    def test_lower_bound(self):
        seg = Segment("low", "z", "lower", 0.0, 0.5, 2.0, 0.5)
        below = np.array([[0.9, 0.2, 0.7, 0.8, 0.6]])  # min 0.2 -> 0.5 - 0.2 = 0.3
        above = np.array([[0.9, 0.7, 0.7, 0.8, 0.75]])  # min 0.7 -> -0.2
        assert seg.distance(T5, below) == pytest.approx([0.3], abs=1e-12)
        assert seg.distance(T5, above) == pytest.approx([-0.2], abs=1e-12)

    def test_use_abs_negative_excursion(self):
        Y = np.array([[0.0, 0.9, -1.4, 0.3, 0.0]])
        # |y| peaks at 1.4 -> 0.4; without abs the peak is 0.9 -> -0.1.
        assert flat_upper(use_abs=True).distance(T5, Y) == pytest.approx([0.4], abs=1e-12)
        assert flat_upper().distance(T5, Y) == pytest.approx([-0.1], abs=1e-12)

    def test_scale_offset(self):
        # (6 - 2) / 4 = 1.0 against 0.9 -> 0.1.
        seg = flat_upper(level=0.9, scale=4.0, offset=2.0)
        Y = np.full((1, 5), 6.0)
        assert seg.distance(T5, Y) == pytest.approx([0.1], abs=1e-12)

    def test_negative_scale_mirrors(self):
        # A falling step from 5 to 0: (y - 5) / -5; y = -0.5 -> 1.1 against upper 1.0 -> 0.1.
        seg = flat_upper(level=1.0, scale=-5.0, offset=5.0)
        Y = np.array([[5.0, 2.0, -0.5, 0.0, 0.0]])
        assert seg.distance(T5, Y) == pytest.approx([0.1], abs=1e-12)

    def test_window_between_samples_no_sample_inside(self):
        # Samples at 0, 1, 2, 3; y = [0, 10, 0, 10]. Window [1.25, 1.75] holds no sample:
        # y(1.25) = 7.5, y(1.75) = 2.5.
        t = np.array([0.0, 1.0, 2.0, 3.0])
        Y = np.array([[0.0, 10.0, 0.0, 10.0]])
        up = Segment("u", "z", "upper", 1.25, 0.0, 1.75, 0.0)
        lo = Segment("l", "z", "lower", 1.25, 5.0, 1.75, 5.0)
        assert up.distance(t, Y) == pytest.approx([7.5], abs=1e-12)
        assert lo.distance(t, Y) == pytest.approx([2.5], abs=1e-12)

    def test_window_between_samples_interpolated_ends_used(self):
        # Window [0.5, 2.5] over samples at 0..3, y = [0, 10, 0, 10]: the sample peak inside is
        # 10 (t = 1); the end values are y(0.5) = 5, y(2.5) = 5. For the lower bound 3, the
        # minimum is the sample at t = 2 (0) -> 3. Against an upper line rising 0 -> 20 over the
        # window (b(1) = 5, b(2) = 15), y - b = [5, 5, -15, -15] -> 5 from the interpolated t0
        # end (tied with t = 1).
        t = np.array([0.0, 1.0, 2.0, 3.0])
        Y = np.array([[0.0, 10.0, 0.0, 10.0]])
        assert Segment("u", "z", "upper", 0.5, 0.0, 2.5, 0.0).distance(t, Y) == pytest.approx([10.0])
        assert Segment("l", "z", "lower", 0.5, 3.0, 2.5, 3.0).distance(t, Y) == pytest.approx([3.0])
        assert Segment("s", "z", "upper", 0.5, 0.0, 2.5, 20.0).distance(t, Y) == pytest.approx([5.0])
        # Only the interpolated t1 end shows the violation: b falls 20 -> 0 over [0.5, 2.5]:
        # b(0.5) = 20, b(1) = 15, b(2) = 5, b(2.5) = 0; y - b = [-15, -5, -5, 5] -> 5 at t1.
        assert Segment("f", "z", "upper", 0.5, 20.0, 2.5, 0.0).distance(t, Y) == pytest.approx([5.0])

    def test_several_rows(self):
        Y = np.array([[0.2, 0.5, 0.8, 0.6, 0.1],
                      [0.2, 0.5, 1.0, 0.6, 0.1],
                      [0.2, 1.3, 0.8, 0.6, 0.1]])
        d = flat_upper().distance(T5, Y)
        assert d.shape == (3,)
        assert d == pytest.approx([-0.2, 0.0, 0.3], abs=1e-12)

    def test_samples_outside_window_ignored(self):
        # Window [0.5, 1.5]: the 5.0 samples at t = 0 and t = 2 are outside; max inside is 0.8.
        Y = np.array([[5.0, 0.4, 0.8, 0.6, 5.0]])
        assert flat_upper(t0=0.5, t1=1.5).distance(T5, Y) == pytest.approx([-0.2], abs=1e-12)


# --------------------------------------------------------------------------
# 2. Step envelopes
# --------------------------------------------------------------------------

ALT_STEP = dict(channel="altitude", rise_time=2.0, rise_pct=80, settling_time=5.0, settling_pct=5,
                overshoot_pct=10, undershoot_pct=5)
TT = np.linspace(0.0, 10.0, 1001)


def by_role(segs):
    """The five segments of one step, by role."""
    out = {}
    for s in segs:
        if "overshoot" in s.name:
            out["overshoot"] = s
        elif "undershoot" in s.name:
            out["undershoot"] = s
        elif "rise" in s.name:
            out["rise"] = s
        elif "(upper)" in s.name:
            out["settle_upper"] = s
        elif "(lower)" in s.name:
            out["settle_lower"] = s
    assert len(out) == 5, [s.name for s in segs]
    return out


def cons_by_role(req, segs, y):
    _, c = req.evaluate(segs, TT, {"z": np.atleast_2d(y)}, np.zeros((np.atleast_2d(y).shape[0], 4, NMET)))
    return {role: c[:, segs.index(s)] for role, s in by_role(segs).items()}


class TestStepEnvelopeNormalised:
    def setup_method(self):
        self.req = Requirements.from_dict({"semantics": "normalised", "step": [dict(ALT_STEP)]})
        self.segs = self.req.segments(paper())

    def test_five_segments_levels_windows(self):
        assert len(self.segs) == 5
        r = by_role(self.segs)
        expect = {  # kind, t0, t1, level
            "overshoot": ("upper", 0.0, 5.0, 1.10),
            "settle_upper": ("upper", 5.0, 10.0, 1.05),
            "settle_lower": ("lower", 5.0, 10.0, 0.95),
            "undershoot": ("lower", 0.0, 2.0, -0.05),
            "rise": ("lower", 2.0, 5.0, 0.80),
        }
        for role, (kind, t0, t1, level) in expect.items():
            s = r[role]
            assert s.kind == kind, role
            assert (s.t0, s.t1) == pytest.approx((t0, t1)), role
            assert (s.v0, s.v1) == pytest.approx((level, level)), role
            assert s.signal == "z"
            assert s.scale == pytest.approx(5.0)
            assert s.offset == pytest.approx(0.0)
            assert not s.use_abs

    def test_first_order_response_satisfies_everything(self):
        # y = 5 (1 - exp(-t)): at 2 s 86.5 % (>= 80 %), at 5 s within 0.7 % (< 5 %), no overshoot.
        y = 5.0 * (1.0 - np.exp(-TT))
        c = cons_by_role(self.req, self.segs, y)
        assert all(v[0] <= 0 for v in c.values())
        e = math.exp
        assert c["overshoot"][0] == pytest.approx((1 - e(-5)) - 1.10, abs=1e-9)
        assert c["settle_upper"][0] == pytest.approx((1 - e(-10)) - 1.05, abs=1e-9)
        assert c["settle_lower"][0] == pytest.approx(0.95 - (1 - e(-5)), abs=1e-9)
        assert c["undershoot"][0] == pytest.approx(-0.05 - 0.0, abs=1e-12)
        assert c["rise"][0] == pytest.approx(0.80 - (1 - e(-2)), abs=1e-9)

    def test_twenty_percent_overshoot(self):
        # Ramp to 6 m (1.2 of the step) at 1 s, back to 5 m at 3 s, flat after.
        y = np.interp(TT, [0, 1, 3, 10], [0, 6, 5, 5])
        c = cons_by_role(self.req, self.segs, y)
        assert c["overshoot"][0] == pytest.approx(0.10, abs=1e-12)
        # Everything else holds: y(2) = 5.5 -> rise 0.8 - 1.0 (min on [2, 5] is 1.0 after 3 s) = -0.2.
        assert c["rise"][0] == pytest.approx(-0.20, abs=1e-12)
        assert c["settle_upper"][0] == pytest.approx(-0.05, abs=1e-12)
        assert c["settle_lower"][0] == pytest.approx(-0.05, abs=1e-12)
        assert c["undershoot"][0] == pytest.approx(-0.05, abs=1e-12)

    def test_too_slow(self):
        # 3.0 m (0.6 of the step) from 2 s to 5 s, then up to 5 m by 6 s.
        y = np.interp(TT, [0, 2, 5, 6, 10], [0, 3, 3, 5, 5])
        c = cons_by_role(self.req, self.segs, y)
        assert c["rise"][0] == pytest.approx(0.8 - 0.6, abs=1e-12)
        assert c["settle_lower"][0] == pytest.approx(0.95 - 0.6, abs=1e-12)  # 3 m at 5 s
        assert c["overshoot"][0] == pytest.approx(0.6 - 1.10, abs=1e-12)
        assert c["settle_upper"][0] == pytest.approx(1.0 - 1.05, abs=1e-12)
        assert c["undershoot"][0] == pytest.approx(-0.05, abs=1e-12)

    def test_undershoot(self):
        # Dips to -0.5 m (-0.1 of the step) at 0.5 s: -0.05 - (-0.1) = +0.05.
        y = np.interp(TT, [0, 0.5, 1.5, 10], [0, -0.5, 5, 5])
        c = cons_by_role(self.req, self.segs, y)
        assert c["undershoot"][0] == pytest.approx(0.05, abs=1e-12)

    def test_several_responses_at_once(self):
        ys = np.stack([5.0 * (1.0 - np.exp(-TT)),
                       np.interp(TT, [0, 1, 3, 10], [0, 6, 5, 5]),
                       np.interp(TT, [0, 2, 5, 6, 10], [0, 3, 3, 5, 5])])
        obj, c = self.req.evaluate(self.segs, TT, {"z": ys}, np.zeros((3, 4, NMET)))
        assert obj.shape == (3,) and c.shape == (3, 5)
        assert obj == pytest.approx([0.0, 0.0, 0.0])
        r = by_role(self.segs)
        assert c[1, self.segs.index(r["overshoot"])] == pytest.approx(0.10, abs=1e-12)
        assert c[2, self.segs.index(r["rise"])] == pytest.approx(0.20, abs=1e-12)
        assert np.all(c[0] <= 0)

    def test_negative_step_mirrors(self):
        down = Requirements.from_dict({"semantics": "normalised", "step": [dict(ALT_STEP, initial=5.0, final=0.0)]})
        dsegs = down.segments(paper())
        r = by_role(dsegs)
        for s in dsegs:
            assert s.scale == pytest.approx(-5.0)
            assert s.offset == pytest.approx(5.0)
        # Same normalised levels and windows as the rising step.
        up = by_role(self.segs)
        for role in r:
            assert r[role].kind == up[role].kind
            assert (r[role].t0, r[role].t1, r[role].v0, r[role].v1) == pytest.approx(
                (up[role].t0, up[role].t1, up[role].v0, up[role].v1))
        # Mirrored responses give the same constraints.
        for y in (5.0 * (1.0 - np.exp(-TT)), np.interp(TT, [0, 1, 3, 10], [0, 6, 5, 5]),
                  np.interp(TT, [0, 2, 5, 6, 10], [0, 3, 3, 5, 5])):
            cu = cons_by_role(self.req, self.segs, y)
            cd = cons_by_role(down, dsegs, 5.0 - y)
            for role in cu:
                assert cd[role] == pytest.approx(cu[role], abs=1e-12), role
        # And by hand: 20 % overshoot of the falling step means dipping to -1 m.
        cd = cons_by_role(down, dsegs, np.interp(TT, [0, 1, 3, 10], [5, -1, 0, 0]))
        assert cd["overshoot"][0] == pytest.approx(0.10, abs=1e-12)

    def test_initial_and_final_keys_override_scenario(self):
        # From 1 m to 3 m: step 2, offset 1; y = 3.3 m -> (3.3 - 1) / 2 = 1.15 -> overshoot +0.05.
        req = Requirements.from_dict({"semantics": "normalised", "step": [dict(ALT_STEP, initial=1.0, final=3.0)]})
        segs = req.segments(paper())
        assert all(s.scale == pytest.approx(2.0) and s.offset == pytest.approx(1.0) for s in segs)
        c = cons_by_role(req, segs, np.interp(TT, [0, 1, 3, 10], [1, 3.3, 3, 3]))
        assert c["overshoot"][0] == pytest.approx(0.05, abs=1e-12)

    def test_step_time_shifts_windows(self):
        req = Requirements.from_dict({"semantics": "normalised", "step": [dict(ALT_STEP, step_time=1.0)]})
        r = by_role(req.segments(paper()))
        assert (r["overshoot"].t0, r["overshoot"].t1) == pytest.approx((1.0, 6.0))
        assert (r["undershoot"].t0, r["undershoot"].t1) == pytest.approx((1.0, 3.0))
        assert (r["rise"].t0, r["rise"].t1) == pytest.approx((3.0, 6.0))
        assert (r["settle_upper"].t0, r["settle_upper"].t1) == pytest.approx((6.0, 10.0))

    def test_angle_step_in_radians(self):
        req = Requirements.from_dict({"semantics": "normalised", "step": [dict(ALT_STEP, channel="roll")]})
        segs = req.segments(paper())
        assert {s.signal for s in segs} == {"phi"}
        assert all(s.scale == pytest.approx(5.0 * DEG) and s.offset == 0.0 for s in segs)


# --------------------------------------------------------------------------
# 3. Signal bounds
# --------------------------------------------------------------------------

class TestBoundNormalised:
    def test_abs_bound_default_scale(self):
        req = Requirements.from_dict({"semantics": "normalised", "bound": [{"signal": "U2_cmd", "abs": True,
                                                 "upper": [[0, 0.5], [10, 0.5]]}]})
        segs = req.segments(paper())
        assert len(segs) == 1
        s = segs[0]
        assert (s.kind, s.signal, s.use_abs) == ("upper", "U2_cmd", True)
        assert s.scale == pytest.approx(0.5)
        assert (s.t0, s.v0, s.t1, s.v1) == pytest.approx((0.0, 1.0, 10.0, 1.0))
        # Peak -0.6: |u| exceeds 0.5 by 0.1 -> 0.1 / 0.5 = 0.2. A signal within +-0.4 -> -0.2.
        u = np.stack([np.interp(TT, [0, 3, 6, 10], [0, -0.6, 0.2, 0]),
                      np.interp(TT, [0, 3, 6, 10], [0, -0.4, 0.4, 0])])
        _, c = req.evaluate(segs, TT, {"U2_cmd": u}, np.zeros((2, 4, NMET)))
        assert c[:, 0] == pytest.approx([0.2, -0.2], abs=1e-12)

    def test_upper_and_lower_share_scale(self):
        # Knots 49 and 0: default scale 49. Lower 0 violated by -4.9 -> 4.9 / 49 = 0.1.
        req = Requirements.from_dict({"semantics": "normalised", "bound": [{"signal": "U1_cmd", "upper": [[0, 49.0], [10, 49.0]],
                                                 "lower": [[0, 0.0], [10, 0.0]]}]})
        segs = req.segments(paper())
        assert [s.kind for s in segs] == ["upper", "lower"]
        assert all(s.scale == pytest.approx(49.0) for s in segs)
        u = np.interp(TT, [0, 5, 10], [20.0, -4.9, 20.0])[None]
        _, c = req.evaluate(segs, TT, {"U1_cmd": u}, np.zeros((1, 4, NMET)))
        assert c[0] == pytest.approx([(20.0 - 49.0) / 49.0, 0.1], abs=1e-12)

    def test_explicit_scale_and_piecewise_knots(self):
        # Upper 2 on [0, 4], ramping to 1 at 8 s, then 1 to 12 s (clipped at the 10 s run end).
        req = Requirements.from_dict({"semantics": "normalised", "bound": [{"signal": "z", "scale": 0.5,
                                                 "upper": [[0, 2.0], [4, 2.0], [8, 1.0], [12, 1.0]]}]})
        with pytest.warns(ScenarioWarning, match=r"bound\[0\] \(z\).*12 s.*10 s"):
            segs = req.segments(paper())
        assert len(segs) == 3
        assert [(s.t0, s.t1) for s in segs] == [(0.0, 4.0), (4.0, 8.0), (8.0, 10.0)]
        assert [v for s in segs for v in (s.v0, s.v1)] == pytest.approx([4.0, 4.0, 4.0, 2.0, 2.0, 2.0])
        # z = 1.6 everywhere: margins 0.4 / 0.5 = -0.8, then at 8 s 1.6 - 1.0 = 0.6 -> +1.2.
        z = np.full((1, TT.size), 1.6)
        _, c = req.evaluate(segs, TT, {"z": z}, np.zeros((1, 4, NMET)))
        assert c[0] == pytest.approx([-0.8, 1.2, 1.2], abs=1e-12)


# --------------------------------------------------------------------------
# 4. Tracking objective
# --------------------------------------------------------------------------

class TestTrack:
    def setup_method(self):
        self.req = Requirements.from_dict({"track": [{"signal": "z", "times": [0, 4, 10],
                                                      "values": [0, 4, 4], "weight": 2.0, "normalize": False}]})

    def test_perfect_tracking_is_zero(self):
        ref = np.interp(TT, [0, 4, 10], [0, 4, 4])
        obj, c = self.req.evaluate([], TT, {"z": ref[None]}, np.zeros((1, 4, NMET)))
        assert obj == pytest.approx([0.0], abs=1e-15)
        assert c.shape == (1, 0)

    def test_offset(self):
        ref = np.interp(TT, [0, 4, 10], [0, 4, 4])
        z = np.stack([ref + 0.1, ref - 0.1, ref])
        obj, _ = self.req.evaluate([], TT, {"z": z}, np.zeros((3, 4, NMET)))
        assert obj == pytest.approx([0.2, 0.2, 0.0], abs=1e-12)  # 2 * 0.1^2 * 10

    def test_default_weight_one(self):
        req = Requirements.from_dict({"track": [{"signal": "z", "times": [0, 10], "values": [1, 1]}]})
        obj, _ = req.evaluate([], TT, {"z": np.full((1, TT.size), 1.3)}, np.zeros((1, 4, NMET)))
        assert obj == pytest.approx([0.09 * 10], abs=1e-12)  # max |r| = 1: normalising changes nothing

    def test_normalised_by_the_reference_magnitude(self):
        # SDO's SignalTracking (Normalize on): the error over the reference's largest |value|, here 4:
        # 2 * (0.1 / 4)^2 * 10 s = 0.0125.
        req = Requirements.from_dict({"track": [{"signal": "z", "times": [0, 4, 10], "values": [0, -4, -4],
                                                 "weight": 2.0}]})
        ref = np.interp(TT, [0, 4, 10], [0, -4, -4])
        obj, _ = req.evaluate([], TT, {"z": (ref + 0.1)[None]}, np.zeros((1, 4, NMET)))
        assert obj == pytest.approx([2.0 * (0.1 / 4.0) ** 2 * 10.0], rel=1e-9)
        with pytest.raises(ScenarioError, match=r"track\[0\].*normalize"):
            Requirements.from_dict({"track": [{"signal": "z", "times": [0, 10], "values": [0, 0]}]})


# --------------------------------------------------------------------------
# 5. Objective weights
# --------------------------------------------------------------------------

def test_objective_weighted_sum():
    req = Requirements.from_dict({"objective": {"disturbance_rmse": 1.0, "state_rmse": {"roll": 100}}})
    assert req.weights == {"disturbance_rmse": {ch: 1.0 for ch in CHANNELS}, "state_rmse": {"roll": 100.0}}
    jd, js = METRIC_NAMES.index("disturbance_rmse"), METRIC_NAMES.index("state_rmse")
    M = np.full((2, 4, NMET), 1e6)  # every unused entry is huge: any leak shows
    M[0, :, jd] = [0.1, 0.2, 0.3, 0.4]
    M[0, :, js] = [0.01, 7.0, 7.0, 7.0]
    M[1, :, jd] = [0.0, 0.0, 0.0, 0.0]
    M[1, :, js] = [0.5, 7.0, 7.0, 7.0]
    obj, c = req.evaluate([], TT, {}, M)
    # Row 0: 0.1 + 0.2 + 0.3 + 0.4 + 100 * 0.01 = 2.0; row 1: 100 * 0.5 = 50.
    assert obj == pytest.approx([2.0, 50.0], abs=1e-12)
    assert c.shape == (2, 0)


def test_objective_channel_order():
    # Weight only altitude (the last channel) on itae.
    req = Requirements.from_dict({"objective": {"itae": {"altitude": 3.0}}})
    M = np.zeros((1, 4, NMET))
    M[0, :, METRIC_NAMES.index("itae")] = [1.0, 2.0, 4.0, 8.0]
    obj, _ = req.evaluate([], TT, {}, M)
    assert obj == pytest.approx([24.0])


def test_objective_and_track_add():
    req = Requirements.from_dict({"objective": {"effort": 0.5},
                                  "track": [{"signal": "z", "times": [0, 10], "values": [0, 0], "weight": 1.0,
                                             "normalize": False}]})
    M = np.zeros((1, 4, NMET))
    M[0, :, METRIC_NAMES.index("effort")] = [1.0, 1.0, 1.0, 1.0]
    obj, _ = req.evaluate([], TT, {"z": np.full((1, TT.size), 0.2)}, M)
    assert obj == pytest.approx([0.5 * 4 + 0.04 * 10], abs=1e-12)


# --------------------------------------------------------------------------
# 6. Bad files
# --------------------------------------------------------------------------

GOOD_BOUND = {"signal": "U2_cmd", "abs": True, "upper": [[0, 1.0], [10, 1.0]]}


@pytest.mark.parametrize("d, needle", [
    ({"objective": {"iae": 1.0}, "bogus": 1}, "bogus"),
    ({"objective": {"iae": 1.0, "rmse": 1.0}}, "objective.rmse"),
    ({"objective": {"rise_time": 1.0}}, "objective.rise_time"),  # a metric, but not an objective one
    ({"objective": {"state_rmse": {"thrust": 1.0}}}, "objective.state_rmse.thrust"),
    ({"objective": {"iae": -1.0}}, "objective.iae"),
    ({"objective": {"iae": "1"}}, "objective.iae"),
    ({"step": [dict(ALT_STEP, channel="thrust")]}, "step[0].channel"),
    ({"step": [{k: v for k, v in ALT_STEP.items() if k != "rise_time"}]}, "step[0].rise_time"),
    ({"step": [{k: v for k, v in ALT_STEP.items() if k != "settling_time"}]}, "step[0].settling_time"),
    ({"step": [dict(ALT_STEP), dict(ALT_STEP, settling_time=1.0)]}, "step[1].settling_time"),
    ({"step": [dict(ALT_STEP, rise_time=0.0)]}, "step[0].rise_time"),
    ({"step": [dict(ALT_STEP, rise_pct=120)]}, "step[0].rise_pct"),
    ({"step": [dict(ALT_STEP, overshoot=10)]}, "step[0].overshoot"),
    ({"bound": [dict(GOOD_BOUND, signal="thrust")]}, "bound[0].signal"),
    ({"bound": [{"signal": "U2_cmd", "abs": True}]}, "bound[0]"),
    ({"bound": [dict(GOOD_BOUND, upper=[0, 1.0, 10, 1.0])]}, "bound[0].upper[0]"),
    ({"bound": [dict(GOOD_BOUND, upper=[[0, 1.0, 2.0], [10, 1.0]])]}, "bound[0].upper[0]"),
    ({"bound": [dict(GOOD_BOUND, upper=[[0, 1.0]])]}, "bound[0].upper"),
    ({"bound": [dict(GOOD_BOUND, upper=1.0)]}, "bound[0].upper"),
    ({"bound": [dict(GOOD_BOUND, lower=[[5, 0.0], [2, 0.0]])]}, "bound[0].lower"),
    ({"bound": [dict(GOOD_BOUND, scale=0.0)]}, "bound[0].scale"),
    ({"track": [{"signal": "nope", "times": [0, 1], "values": [0, 1]}]}, "track[0].signal"),
    ({"track": [{"signal": "z", "times": [0, 1, 2], "values": [0, 1]}]}, "track[0]"),
    ({"track": [{"signal": "z", "times": [2, 1], "values": [0, 1]}]}, "track[0].times"),
    ({"bound": [GOOD_BOUND], "robust": {"method": "sobol", "ranges": {"vehicle.mass": [1.7, 2.3]}}},
     "robust.method"),
    ({"bound": [GOOD_BOUND], "robust": {"samples": 4}}, "robust.ranges"),
    ({"bound": [GOOD_BOUND], "robust": {"ranges": {"vehicle.mass": [2.3, 1.7]}}}, "robust.ranges.vehicle.mass"),
    ({"bound": [GOOD_BOUND], "robust": {"ranges": {"vehicle.mass": 2.0}}}, "robust.ranges.vehicle.mass"),
    ({"bound": [GOOD_BOUND], "robust": {"aggregate": "median", "ranges": {"vehicle.mass": [1.7, 2.3]}}},
     "robust.aggregate"),
    ({"bound": [GOOD_BOUND], "robust": {"samples": 0, "ranges": {"vehicle.mass": [1.7, 2.3]}}},
     "robust.samples"),
    ({}, "nothing to optimise"),
    ({"name": "x", "description": "y"}, "nothing to optimise"),
])
def test_bad_dict(d, needle):
    with pytest.raises(ScenarioError) as ei:
        Requirements.from_dict(d)
    assert needle in str(ei.value)


def test_bound_abs_must_be_boolean():
    with pytest.raises(ScenarioError, match=r"bound\[0\]\.abs"):
        Requirements.from_dict({"bound": [dict(GOOD_BOUND, abs="false")]})


def test_settling_beyond_simulation():
    req = Requirements.from_dict({"step": [dict(ALT_STEP, settling_time=12.0)]})
    with pytest.raises(ScenarioError, match=r"step\[0\] \(altitude\).*settling"):
        req.segments(paper())
    # step_time pushes an otherwise fine settling time past the end as well.
    req = Requirements.from_dict({"step": [dict(ALT_STEP, step_time=6.0)]})
    with pytest.raises(ScenarioError, match=r"step\[0\]"):
        req.segments(paper())


def test_zero_size_step():
    req = Requirements.from_dict({"step": [dict(ALT_STEP, initial=5.0)]})  # reference is 5 m too
    with pytest.raises(ScenarioError, match=r"step\[0\].*zero size"):
        req.segments(paper())
    req = Requirements.from_dict({"step": [dict(ALT_STEP, initial=2.0, final=2.0)]})
    with pytest.raises(ScenarioError, match="zero size"):
        req.segments(paper())


def test_load_bad_files(tmp_path):
    missing = tmp_path / "nope.toml"
    with pytest.raises(ScenarioError, match="does not exist"):
        Requirements.load(missing)
    bad_toml = tmp_path / "bad.toml"
    bad_toml.write_text("[objective\n")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        Requirements.load(bad_toml)
    unknown = tmp_path / "unknown.toml"
    unknown.write_text('[objective]\niae = 1.0\n\n[[step]]\nchannel = "thrust"\nrise_time = 1\nsettling_time = 2\n')
    with pytest.raises(ScenarioError) as ei:
        Requirements.load(unknown)
    assert "step[0].channel" in str(ei.value) and "unknown.toml" in str(ei.value)


def test_load_toml_file(tmp_path):
    p = tmp_path / "r.toml"
    p.write_text('name = "mine"\n[[bound]]\nsignal = "U4_cmd"\nabs = true\nupper = [[0, 0.2], [10, 0.2]]\n')
    req = Requirements.load(p)
    assert req.name == "mine"
    segs = req.segments(paper())
    # SDO semantics: |U4_cmd| <= 0.2 is the two bounds U4_cmd <= 0.2 and U4_cmd >= -0.2, in N m.
    assert [(s.kind, s.v0, s.v1, s.scale, s.use_abs) for s in segs] == [("upper", 0.2, 0.2, 1.0, False),
                                                                        ("lower", -0.2, -0.2, 1.0, False)]


# --------------------------------------------------------------------------
# 7. Presets
# --------------------------------------------------------------------------

def test_paper_preset():
    req = Requirements.load("paper")
    assert req.name == "paper" and req.semantics == "sdo"
    assert req.robust is None
    segs = req.segments(paper())
    # 4 envelopes of 5 edges, U1 upper and lower, and |U2|, |U3|, |U4| as two bounds each.
    assert len(segs) == 4 * 5 + 2 + 3 * 2
    assert req.weights == {"disturbance_rmse": {ch: 1.0 for ch in CHANNELS}}
    # Altitude envelope, in metres: 0 -> 5 m, rise 80 % (4 m) by 4 s, 5 % band (4.75..5.25 m) from
    # 6.5 s to 1.5 x 6.5 = 9.75 s.
    alt = by_role([s for s in segs if s.signal == "z"])
    assert alt["rise"].v0 == pytest.approx(4.0) and (alt["rise"].t0, alt["rise"].t1) == (4.0, 6.5)
    assert alt["settle_lower"].v0 == pytest.approx(4.75) and alt["settle_lower"].t1 == pytest.approx(9.75)
    assert alt["overshoot"].v0 == pytest.approx(5.5) and alt["overshoot"].tol == pytest.approx(5e-4)
    # Roll envelope in radians: step 5 deg, 25 % overshoot, 20 % band from 3 s to 4.5 s, 75 % rise.
    roll = by_role([s for s in segs if s.signal == "phi"])
    assert roll["overshoot"].v0 == pytest.approx(1.25 * 5.0 * DEG)
    assert (roll["settle_upper"].t0, roll["settle_upper"].t1, roll["settle_upper"].v0) == pytest.approx(
        (3.0, 4.5, 1.20 * 5.0 * DEG))
    assert roll["rise"].v0 == pytest.approx(0.75 * 5.0 * DEG)
    # |U4_cmd| <= 0.15 N m: U4_cmd <= 0.15 and U4_cmd >= -0.15.
    u4 = [s for s in segs if s.signal == "U4_cmd"]
    assert [(s.kind, s.v0, s.v1) for s in u4] == [("upper", 0.15, 0.15), ("lower", -0.15, -0.15)]
    assert all(s.tol == pytest.approx(1.5e-5) and s.scale == 1.0 and not s.use_abs for s in u4)


def test_strict_preset():
    req = Requirements.load("strict")
    assert req.name == "strict"
    segs = req.segments(paper())
    assert len(segs) == 4 * 5 + 2 + 3 * 2
    assert req.robust["samples"] == 6
    assert req.robust["seed"] == 1
    assert req.robust["method"] == "lhs"
    assert req.robust["aggregate"] == "mean"
    assert req.robust["ranges"] == {"vehicle.mass": (1.7, 2.3), "vehicle.z_G": (0.04, 0.12),
                                    "disturbances.wind_beta": (0.5, 1.5)}
    assert req.weights["state_rmse"] == {"roll": 100.0, "pitch": 100.0, "yaw": 100.0, "altitude": 10.0}
    u1 = [s for s in segs if s.signal == "U1_cmd"]
    assert [(s.kind, s.v0) for s in u1] == [("upper", 45.0), ("lower", 2.0)]
    alt = by_role([s for s in segs if s.signal == "z"])
    assert alt["settle_upper"].t1 == pytest.approx(7.5)  # 1.5 x 5 s


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_presets_pass_sdo_spec_checks_and_stay_inside_the_run(name, recwarn):
    req = Requirements.load(name)
    for s in req.steps:
        assert s.rise_pct < 100 - s.settling_pct and s.overshoot_pct > s.settling_pct
    req.segments(paper())
    assert not [w for w in recwarn if issubclass(w.category, ScenarioWarning)]


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_preset_by_path(name):
    a = Requirements.load(name)
    b = Requirements.load(PRESETS[name])
    assert a.segments(paper()) == b.segments(paper())


@pytest.mark.parametrize("d,key", [
    ({"objective": {"iae": 0.0}}, "nothing to optimise"),
    ({"semantics": "normalised", "bound": [{"signal": "U2_cmd", "abs": True, "upper": [[0, 0.0], [10, 0.0]]}]},
     "scale"),
    ({"objective": {"iae": 1.0}, "robust": {"samples": 2.7, "ranges": {"vehicle.mass": [1, 2]}}}, "robust.samples"),
    ({"objective": {"iae": 1.0}, "scenario": {"vehicle": {"mass": -1}}}, "scenario"),
    ({"objective": {"iae": 1.0}, "scenario": 5}, "scenario"),
])
def test_more_bad_requirements(d, key):
    with pytest.raises(ScenarioError, match=key):
        Requirements.from_dict(d)


def test_bounds_entirely_after_the_run_are_refused():
    req = Requirements.from_dict({"bound": [{"signal": "U1", "upper": [[12, 1.0], [20, 1.0]]}]})
    with pytest.raises(ScenarioError, match=r"bound\[0\]"):
        req.segments(paper())


def test_unsettled_response_counts_as_settling_at_the_end():
    from qmadrc.metrics import METRIC_NAMES, NMET

    req = Requirements.from_dict({"objective": {"settling_time": {"altitude": 1.0}}})
    m = np.zeros((2, 4, NMET))
    m[0, 3, METRIC_NAMES.index("settling_time")] = np.nan
    m[1, 3, METRIC_NAMES.index("settling_time")] = 2.5
    t = np.linspace(0, 10, 11)
    obj, _ = req.evaluate([], t, {}, m)
    assert list(obj) == [10.0, 2.5]


# --------------------------------------------------------------------------
# 8. An audit's cases, in SDO's semantics: signal units, every sample
# --------------------------------------------------------------------------

T1K = np.arange(0.0, 10.0, 1e-3)  # a 10 s run logged at the 1 kHz control rate
ZETA, WN = 0.5, 2.0
WD = WN * math.sqrt(1 - ZETA**2)  # sqrt(3)


def second_order(t, amplitude=5.0):
    """amplitude x the unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2) (closed form)."""
    s = ZETA * WN
    return amplitude * (1 - np.exp(-s * t) * (np.cos(WD * t) + s / WD * np.sin(WD * t)))


SDO_STEP = dict(channel="altitude", initial=0.0, final=5.0, rise_time=1.0, rise_pct=80, settling_time=4.0,
                settling_pct=5, overshoot_pct=10, undershoot_pct=1)


class TestSdoStep:
    """A zeta = 0.5, wn = 2 step from 0 to 5 m against SDO's envelope, by hand.

    The response peaks at tp = pi / wd with overshoot exp(-pi zeta / sqrt(1 - zeta^2)), has its
    extrema at k pi / wd (alternately above and below 5 by 5 exp(-k pi / sqrt(3))), and rises
    monotonically before tp. So on each edge the extreme is at an extremum inside the edge or at
    an end, all known in closed form.
    """

    def constraints(self, y, semantics="sdo", step=SDO_STEP):
        req = Requirements.from_dict({"semantics": semantics, "step": [dict(step)]})
        segs = req.segments(paper())
        _, c = req.evaluate(segs, T1K, {"z": y[None]}, np.zeros((1, 4, NMET)))
        return {role: c[0, segs.index(s)] for role, s in by_role(segs).items()}, by_role(segs)

    def test_the_five_sdo_values(self):
        c, segs = self.constraints(second_order(T1K))
        peak = 5.0 * (1 + math.exp(-math.pi / math.sqrt(3)))  # 5.8152 m at 1.8138 s
        y1 = 5.0 * (1 - math.exp(-1.0) * (math.cos(WD) + math.sin(WD) / WD))  # y(rise time) = 4.2471 m
        second_max = 5.0 * (1 + math.exp(-3 * math.pi / math.sqrt(3)))  # at 3 pi / wd = 5.441 s, inside [4, 6]
        # On [4, 6] the response rises to the second maximum (5.44 s) and falls after it: its minimum
        # is at an end.
        y4, y6 = (5.0 * (1 - math.exp(-t) * (math.cos(WD * t) + math.sin(WD * t) / WD)) for t in (4.0, 6.0))
        assert c["overshoot"] == pytest.approx(peak - 5.5, abs=2e-6)  # +0.3152 m: violated
        assert c["undershoot"] == pytest.approx(-0.05 - 0.0, abs=1e-12)  # lowest on [0, 1] is y(0) = 0
        assert c["rise"] == pytest.approx(4.0 - y1, abs=1e-9)  # lowest on [1, 4] is y(1) (< the 4.867 m dip)
        assert c["settle_upper"] == pytest.approx(second_max - 5.25, abs=2e-6)
        assert c["settle_lower"] == pytest.approx(4.75 - min(y4, y6), abs=1e-9)
        # The last settling edges end at 1.5 x 4 s = 6 s (MathWorks' stepspec), not at the run's end.
        assert segs["settle_upper"].t1 == pytest.approx(6.0) and segs["settle_lower"].t1 == pytest.approx(6.0)

    def test_normalised_semantics_divide_by_the_step_and_run_to_the_end(self):
        c, segs = self.constraints(second_order(T1K), "normalised")
        peak = 5.0 * (1 + math.exp(-math.pi / math.sqrt(3)))
        assert c["overshoot"] == pytest.approx((peak - 5.5) / 5.0, abs=1e-6)
        assert segs["settle_upper"].t1 == pytest.approx(10.0)

    def test_falling_step(self):
        # From 5 m to 0: y = 5 - the rising response. SDO swaps the bounds: the overshoot bound is a
        # lower bound at 0 - 10 % of 5 m = -0.5 m, the rise bound an upper one at 5 - 80 % x 5 = 1 m.
        down = dict(SDO_STEP, initial=5.0, final=0.0)
        c, segs = self.constraints(5.0 - second_order(T1K), step=down)
        assert {r: s.kind for r, s in segs.items()} == {"overshoot": "lower", "settle_upper": "lower",
                                                       "undershoot": "upper", "rise": "upper",
                                                       "settle_lower": "upper"}
        assert segs["overshoot"].v0 == pytest.approx(-0.5) and segs["rise"].v0 == pytest.approx(1.0)
        assert segs["undershoot"].v0 == pytest.approx(5.05)
        peak = 5.0 * math.exp(-math.pi / math.sqrt(3))  # the dip below 0: -0.8152 m
        assert c["overshoot"] == pytest.approx(-0.5 + peak, abs=2e-6)
        y1 = 5.0 * math.exp(-1.0) * (math.cos(WD) + math.sin(WD) / WD)  # 5 - y_rising(1) = 0.7529 m
        assert c["rise"] == pytest.approx(y1 - 1.0, abs=1e-9)

    def test_bad_envelopes_are_refused_by_name(self):
        with pytest.raises(ScenarioError, match=r"step\[0\]\.rise_pct = 80 must be < 100 - settling_pct = 80"):
            Requirements.from_dict({"step": [dict(SDO_STEP, rise_pct=80, settling_pct=20)]})
        with pytest.raises(ScenarioError, match=r"step\[0\]\.overshoot_pct = 5 must be > settling_pct = 5"):
            Requirements.from_dict({"step": [dict(SDO_STEP, overshoot_pct=5, settling_pct=5)]})
        with pytest.raises(ScenarioError, match=r"step\[0\]\.settling_time = 1 must be > rise_time = 1"):
            Requirements.from_dict({"step": [dict(SDO_STEP, settling_time=1.0)]})

    def test_a_settling_edge_past_the_end_warns_and_is_cut(self):
        # Settling at 8 s: SDO's edges would end at 12 s, after the 10 s run.
        with pytest.warns(ScenarioWarning, match=r"step\[0\] \(altitude\).*12 s.*10 s"):
            segs = Requirements.from_dict({"step": [dict(SDO_STEP, settling_time=8.0)]}).segments(paper())
        assert by_role(segs)["settle_upper"].t1 == pytest.approx(10.0)


def test_a_spike_between_decimated_samples_is_seen():
    """U1_cmd at 30 N with a 4 ms spike to 51 N (samples 2.001 ... 2.004 s) against 49 N: every
    1 kHz sample counts, so the constraint is 51 - 49 = +2 N. Every 5th sample (200 Hz: 2.000,
    2.005 s) would miss the spike and read 30 - 49 = -19 N."""
    u = np.full(T1K.size, 30.0)
    u[2001:2005] = [40.0, 51.0, 45.0, 35.0]
    req = Requirements.from_dict({"bound": [{"signal": "U1_cmd", "upper": [[0, 49.0], [10, 49.0]]}]})
    segs = req.segments(paper())
    _, c = req.evaluate(segs, T1K, {"U1_cmd": u[None]}, np.zeros((1, 4, NMET)))
    assert c[0, 0] == pytest.approx(2.0, abs=1e-12)
    _, c5 = req.evaluate(segs, T1K[::5], {"U1_cmd": u[None, ::5]}, np.zeros((1, 4, NMET)))
    assert c5[0, 0] == pytest.approx(-19.0, abs=1e-12)


def test_abs_bound_with_unequal_excursions_is_two_bounds():
    """|U2_cmd| <= 1 with excursions +0.7 and -1.3: SDO's two bounds give 0.7 - 1 = -0.3 (upper)
    and -1 - (-1.3) = +0.3 (the mirrored lower); the normalised form one constraint, 1.3 - 1."""
    u = np.interp(T1K, [0, 2, 4, 6, 10], [0, 0.7, 0, -1.3, 0])
    spec = {"signal": "U2_cmd", "abs": True, "upper": [[0, 1.0], [10, 1.0]]}
    req = Requirements.from_dict({"bound": [spec]})
    segs = req.segments(paper())
    _, c = req.evaluate(segs, T1K, {"U2_cmd": u[None]}, np.zeros((1, 4, NMET)))
    assert [s.kind for s in segs] == ["upper", "lower"]
    assert c[0] == pytest.approx([-0.3, 0.3], abs=1e-12)
    ours = Requirements.from_dict({"semantics": "normalised", "bound": [spec]})
    osegs = ours.segments(paper())
    _, co = ours.evaluate(osegs, T1K, {"U2_cmd": u[None]}, np.zeros((1, 4, NMET)))
    assert len(osegs) == 1 and co[0] == pytest.approx([0.3], abs=1e-12)
    with pytest.raises(ScenarioError, match=r"bound\[0\].*abs = true"):
        Requirements.from_dict({"bound": [dict(spec, lower=[[0, 0.1], [10, 0.1]])]})


def test_a_bound_past_the_end_of_the_run_warns_and_is_cut():
    # Upper bound rising from 1 at 0 s to 3 at 20 s on a 10 s run: cut at 10 s, where it is 2.
    req = Requirements.from_dict({"bound": [{"signal": "z", "upper": [[0, 1.0], [20, 3.0]]}]})
    with pytest.warns(ScenarioWarning, match=r"bound\[0\] \(z\): its knots run to 20 s, after the run's end \(10 s\)"):
        segs = req.segments(paper())
    assert [(s.t0, s.v0, s.t1, s.v1) for s in segs] == [pytest.approx((0.0, 1.0, 10.0, 2.0))]
    # z = 2.5 everywhere: the line's lowest point is 1 at t = 0 -> +1.5 m.
    _, c = req.evaluate(segs, T1K, {"z": np.full((1, T1K.size), 2.5)}, np.zeros((1, 4, NMET)))
    assert c[0, 0] == pytest.approx(1.5, abs=1e-12)


def test_tolerances_are_raw_and_per_requirement():
    req = Requirements.from_dict({"tolerance": 0.01, "bound": [
        {"signal": "z", "upper": [[0, 1.0], [10, 1.0]]},
        {"signal": "U1_cmd", "upper": [[0, 49.0], [10, 49.0]], "tolerance": 0.5}]})
    assert [s.tol for s in req.segments(paper())] == [0.01, 0.5]
    assert Requirements.from_dict({"bound": [{"signal": "z", "upper": [[0, 1.0], [10, 1.0]]}]}).segments(
        paper())[0].tol == 1e-3
    with pytest.raises(ScenarioError, match=r"bound\[0\]\.tolerance"):
        Requirements.from_dict({"bound": [{"signal": "z", "upper": [[0, 1.0], [10, 1.0]], "tolerance": -1}]})
    with pytest.raises(ScenarioError, match=r"bound\[0\]\.scale: only with semantics = 'normalised'"):
        Requirements.from_dict({"bound": [{"signal": "z", "upper": [[0, 1.0], [10, 1.0]], "scale": 2.0}]})
    with pytest.raises(ScenarioError, match=r"semantics"):
        Requirements.from_dict({"semantics": "raw", "objective": {"iae": 1.0}})


class TestPhasePlaneAndMonotonic:
    def test_landing_descent_rate_against_height(self):
        """z falls from 5 m to 0 at 1 m/s. dz >= -0.5 - 0.2 z over z in [0, 5] is violated most at
        z = 0: -0.5 - (-1) = +0.5 m/s; dz <= 0 holds by 1 m/s."""
        t = np.linspace(0.0, 5.0, 5001)
        z, dz = 5.0 - t, np.full(t.size, -1.0)
        req = Requirements.from_dict({"phase_plane": [{"x": "z", "y": "dz", "lower": [[0.0, -0.5], [5.0, -1.5]],
                                                       "upper": [[0.0, 0.0], [5.0, 0.0]]}]})
        segs = req.segments(paper())
        assert [(s.kind, s.signal, s.xsignal) for s in segs] == [("upper", "dz", "z"), ("lower", "dz", "z")]
        _, c = req.evaluate(segs, t, {"z": z[None], "dz": dz[None]}, np.zeros((1, 4, NMET)))
        assert c[0] == pytest.approx([-1.0, 0.5], abs=1e-12)
        # A trajectory that never enters the edge's span meets it.
        _, c = req.evaluate(segs, t, {"z": np.full((1, t.size), 7.0), "dz": dz[None]}, np.zeros((1, 4, NMET)))
        assert np.all(c[0] < 0)

    def test_monotonic_take_off(self):
        """z = 0, 1, 2, then down to 1.4, then up to 3: the largest fall below an earlier value is
        2 - 1.4 = 0.6 m (non-decreasing), the largest rise 3 - 0 = 3 m (non-increasing); within
        [0, 2] s (before the dip) 0."""
        t = np.linspace(0.0, 4.0, 4001)
        z = np.interp(t, [0, 1, 2, 3, 4], [0, 1, 2, 1.4, 3])
        req = Requirements.from_dict({"monotonic": [{"signal": "z"}, {"signal": "z", "direction": "decreasing"},
                                                    {"signal": "z", "start": 0.0, "end": 2.0}]})
        segs = req.segments(paper())
        assert [s.kind for s in segs] == ["increasing", "decreasing", "increasing"]
        _, c = req.evaluate(segs, t, {"z": z[None]}, np.zeros((1, 4, NMET)))
        assert c[0] == pytest.approx([0.6, 3.0, 0.0], abs=1e-9)
        with pytest.raises(ScenarioError, match=r"monotonic\[0\]\.direction"):
            Requirements.from_dict({"monotonic": [{"signal": "z", "direction": "up"}]})
        with pytest.raises(ScenarioError, match=r"monotonic\[0\]\.end"):
            Requirements.from_dict({"monotonic": [{"signal": "z", "start": 3.0, "end": 2.0}]})
        with pytest.raises(ScenarioError, match=r"phase_plane\[0\]\.lower\[1\]\[0\]"):
            Requirements.from_dict({"phase_plane": [{"x": "z", "y": "dz", "lower": [[1.0, 0.0], [1.0, 1.0]]}]})


    def test_an_empty_band_is_refused_by_name_with_the_allowed_relation(self):
        """The lower edge crosses the upper one at z = 2 (both piecewise linear): above it the band
        is empty; touching bounds (a band of no width) and disjoint x spans are accepted."""
        pp = {"x": "z", "y": "dz", "upper": [[0.0, 0.0], [5.0, 0.0]]}
        with pytest.raises(ScenarioError) as e:
            Requirements.from_dict({"phase_plane": [{**pp, "lower": [[0.0, -1.0], [1.0, -0.5], [4.0, 1.0]]}]})
        assert str(e.value) == ("phase_plane[0]: the band is empty at z = 4, where the lower bound (1) is above the "
                                "upper bound (0); the lower bound must be <= the upper bound wherever both are given")
        with pytest.raises(ScenarioError, match=r"phase_plane\[0\]: the band is empty at z = 3\b"):
            Requirements.from_dict({"phase_plane": [{**pp, "upper": [[3.0, 0.0], [9.0, 3.0]],
                                                     "lower": [[0.0, 0.0], [4.0, 0.1]]}]})
        Requirements.from_dict({"phase_plane": [{**pp, "lower": [[0.0, -1.0], [5.0, 0.0]]}]})
        Requirements.from_dict({"phase_plane": [{**pp, "lower": [[6.0, 1.0], [7.0, 1.0]]}]})

    def test_an_empty_time_bound_band_is_refused_too_and_a_jump_is_read_from_both_sides(self):
        """A [[bound]] with both edges is a band in t: an upper edge that steps down (two knots at
        t = 2) below the lower one is refused at the jump; one that steps down to the lower edge
        exactly is a band of no width, accepted."""
        b = {"signal": "z", "lower": [[0.0, 0.0], [10.0, 0.0]]}
        with pytest.raises(ScenarioError, match=r"^bound\[0\]: the band is empty at t = 2, where the lower bound "
                                                r"\(0\) is above the upper bound \(-0\.5\)"):
            Requirements.from_dict({"bound": [{**b, "upper": [[0.0, 6.0], [2.0, 6.0], [2.0, -0.5], [10.0, -0.5]]}]})
        Requirements.from_dict({"bound": [{**b, "upper": [[0.0, 6.0], [2.0, 6.0], [2.0, 0.0], [10.0, 0.0]]}]})


def test_the_cli_refuses_a_bad_envelope_by_name(tmp_path, capsys):
    from qmadrc.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text('[[step]]\nchannel = "altitude"\nrise_time = 2\nsettling_time = 5\nrise_pct = 80\n'
                   'settling_pct = 20\n')
    assert main(["assess", "--requirements", str(bad)]) == 2
    assert "step[0].rise_pct = 80 must be < 100 - settling_pct = 80" in capsys.readouterr().err


# --- the file's key tables (qmadrc.fields, the one validation family) ---------------------------


def test_every_requirements_key_is_declared_in_a_table_with_its_doc():
    from qmadrc import requirements as rq

    tables = [rq.TOP_TABLE, rq.OBJECTIVE_TABLE, rq.STEP_TABLE, rq.BOUND_TABLE, rq.TRACK_TABLE,
              rq.PHASE_PLANE_TABLE, rq.MONOTONIC_TABLE, rq.MARGIN_TABLE, rq.ROBUST_TABLE]
    assert all(k.doc for t in tables for k in t.keys)
    assert set(rq.OBJECTIVE_TABLE.by_name) == set(rq.OBJECTIVE_METRICS)
    assert set(rq.MARGIN_TABLE.by_name) == {"channel", *rq.MARGIN_LIMITS}


@pytest.mark.parametrize("d, msg", [
    ({"step": [{"channel": "roll", "settling_time": 2.0}]}, r"^step\[0\]\.rise_time is required \(a time > 0 s\)$"),
    ({"step": [{"rise_time": 1.0, "settling_time": 2.0}]}, r"^step\[0\]\.channel is required \(one of roll, "),
    ({"bound": [{"upper": [[0, 1.0], [1, 1.0]]}]}, r"^bound\[0\]\.signal is required \(a logged signal"),
    ({"objective": {"iae": 1.0}, "robust": {"samples": 2}}, r"^robust\.ranges is required"),
    ({"margin": [{"channel": "roll", "phase_margin_deg": 200}]},
     r"^margin\[0\]\.phase_margin_deg = 200 is not allowed: must be a finite number > 0 and <= 180$"),
    ({"monotonic": [{"signal": "z", "start": -1}]}, r"^monotonic\[0\]\.start = -1 is not allowed: must be a finite "
                                                   r"number >= 0$"),
])
def test_a_missing_or_bad_key_is_refused_by_its_dotted_name_and_what_it_takes(d, msg):
    with pytest.raises(ScenarioError, match=msg):
        Requirements.from_dict(d)
