"""The ESO and ADRC block against linear theory."""

import doctest
import math

import numpy as np
import pytest
from scipy import signal
from scipy.integrate import solve_ivp
from scipy.linalg import expm

import qmadrc.adrc
from qmadrc.adrc import (ADRC, MAX_BANDWIDTH, MAX_ESO_GAIN, PAPER_ESO_GAINS, check_eso_gains, discretise, error_matrix,
                         eso_correct, eso_predict, gains_from_bandwidth, observer_matrices, observer_poles,
                         pd_from_bandwidth)
from qmadrc.errors import ParameterError


def run_observer(p, T, t_end, f, u, b=2.0, method="zoh", y0=0.0, v0=0.0):
    """Observer on the exact double integrator ydd = f(t) + b u(t), u held per sample.

    The plant is integrated exactly enough (solve_ivp, tight) between samples.
    Returns sample times, true (y, ydot, f) and estimates (n, 3).
    """
    Phi, Gam = discretise(p, T, method)
    n = int(round(t_end / T))
    xh = np.array([y0, 0.0, 0.0])
    x = np.array([y0, v0])
    ts, truth, est = [], [], []
    for k in range(n):
        t = k * T
        uk = u(t)
        ts.append(t)
        truth.append((x[0], x[1], f(t)))
        eso_correct(xh[None], Gam[None], 0, x[0])
        est.append(xh.copy())
        eso_predict(xh[None], Phi[None], Gam[None], 0, b * uk, x[0])
        sol = solve_ivp(lambda tt, s: [s[1], f(tt) + b * uk], (t, t + T), x, rtol=1e-11, atol=1e-12)
        x = sol.y[:, -1]
    return np.array(ts), np.array(truth), np.array(est)


def test_bandwidth_parameterisation_places_poles():
    p = gains_from_bandwidth(20.0)
    assert p == (60.0, 1200.0, 8000.0)
    assert np.allclose(np.sort_complex(observer_poles(p)), [-20, -20, -20], atol=1e-3)
    assert pd_from_bandwidth(5.0) == (25.0, 10.0)


def test_table2_observer_poles_as_reading_md_states():
    poles = observer_poles(PAPER_ESO_GAINS)
    slow = poles[np.argmin(np.abs(poles))]
    assert slow.real == pytest.approx(-1.043, abs=1e-3)
    pair = poles[np.abs(poles.imag) > 0]
    assert np.allclose(sorted(pair.imag), [-51.71, 51.71], atol=0.01)
    assert pair[0].real == pytest.approx(-14.26, abs=0.01)


def test_forward_euler_with_table2_gains_is_refused_at_100_hz():
    with pytest.raises(ParameterError, match="spectral radius"):
        discretise(PAPER_ESO_GAINS, 0.01, "euler")
    discretise(PAPER_ESO_GAINS, 0.01, "zoh")  # ZOH maps s to exp(sT): stable at any rate
    Phi, Gam = discretise(PAPER_ESO_GAINS, 0.001, "euler")
    assert np.max(np.abs(np.linalg.eigvals(error_matrix(Phi, Gam)))) < 1


def test_non_hurwitz_gains_are_refused():
    with pytest.raises(ParameterError, match="Hurwitz"):
        discretise((1.0, 1.0, 5.0), 1e-3)


def test_constant_disturbance_error_decays_as_linear_theory_says():
    """With f constant the error obeys e' = (A - LC) e exactly; compare at a fine rate."""
    p = gains_from_bandwidth(15.0)
    f0, b = 3.0, 2.0
    ts, truth, est = run_observer(p, 1e-4, 1.0, lambda t: f0, lambda t: 0.5, b=b)
    Ao, _ = observer_matrices(p)
    e0 = truth[0] - est[0]
    pred = np.array([expm(Ao * t) @ e0 for t in ts[::500]])
    err = (truth - est)[::500]
    assert np.max(np.abs(err - pred)) < 2e-3 * np.max(np.abs(e0))
    assert abs(est[-1, 2] - f0) < 1e-3


@pytest.mark.slow
def test_sinusoidal_disturbance_is_estimated_with_the_predicted_gain_and_phase():
    """F_hat / F = p3 / (s^3 + p1 s^2 + p2 s + p3) in steady state."""
    for p in (gains_from_bandwidth(10.0), PAPER_ESO_GAINS):
        w, A = 2.0, 1.5
        ts, truth, est = run_observer(p, 1e-3, 12.0, lambda t: A * math.sin(w * t), lambda t: 0.2 * math.cos(t))
        _, H = signal.freqs([p[2]], [1.0, *p], worN=[w])
        pred = A * np.abs(H[0]) * np.sin(w * ts + np.angle(H[0]))
        late = ts > 8.0
        # The discrete observer departs from the continuous transfer function by O(T): well
        # under 1 % at 1 kHz and 2 rad/s.
        assert np.max(np.abs(est[late, 2] - pred[late])) < 0.01 * A


def test_zoh_observer_converges_to_the_continuous_one_as_the_rate_grows():
    p = gains_from_bandwidth(20.0)
    y = lambda t: 0.5 * t**2 + (3 * t - math.sin(3 * t)) / 9  # y'' = 1 + sin 3t, y(0) = y'(0) = 0  # noqa: E731
    Ao, Bo = observer_matrices(p)
    cont = solve_ivp(lambda t, s: Ao @ s + Bo @ np.array([0.0, y(t)]), (0, 2.0), np.zeros(3),
                     rtol=1e-11, atol=1e-12, dense_output=True)
    errs = []
    for T in (1e-2, 1e-3, 1e-4):
        Phi, Gam = discretise(p, T)
        xh = np.zeros(3)
        n = int(round(2.0 / T))
        e = 0.0
        for k in range(n):
            eso_correct(xh[None], Gam[None], 0, y(k * T))
            e = max(e, np.max(np.abs(xh - cont.sol(k * T))))
            eso_predict(xh[None], Phi[None], Gam[None], 0, 0.0, y(k * T))
        errs.append(e)
    assert errs[0] > errs[1] > errs[2]
    assert errs[1] / errs[2] == pytest.approx(10, rel=0.3)  # first order in T (y held per sample)
    assert errs[0] / errs[2] > 50


def test_adrc_block_makes_an_uncertain_plant_behave_like_the_ideal_pd_loop():
    """y'' = f(t) + b u with unknown f: the closed loop approaches y'' = kp (r - y) - kd y'."""
    wc, b, T = 4.0, 5.0, 1e-3
    c = ADRC(b0=b, dt=T, eso_bandwidth=60.0, controller_bandwidth=wc)
    f = lambda t: 3.0 + math.sin(2 * t)  # noqa: E731
    x = np.zeros(2)
    ys = []
    n = 4000
    for k in range(n):
        t = k * T
        u = c.update(x[0], 1.0)
        ys.append(x[0])
        x = solve_ivp(lambda tt, s: [s[1], f(tt) + b * u], (t, t + T), x, rtol=1e-10, atol=1e-12).y[:, -1]
    t = np.arange(n) * T
    ideal = 1 - (1 + wc * t) * np.exp(-wc * t)
    assert np.max(np.abs(np.array(ys) - ideal)) < 0.03
    assert abs(c.estimate[2] - f(n * T)) < 0.05


def test_adrc_block_observer_sees_the_clipped_input():
    c = ADRC(b0=1.0, dt=1e-3, eso_bandwidth=30.0, kp=100.0, kd=20.0, u_limits=(-0.5, 0.5))
    x = np.zeros(2)
    f0 = 2.0
    for _ in range(3000):
        u = c.update(x[0], -50.0)  # far-away target: u sits at its limit
        assert -0.5 <= u <= 0.5
        x = x + 1e-3 * np.array([x[1], 0.0]) + np.array([0.5e-6, 1e-3]) * (f0 + u)
    assert c.u == -0.5
    assert c.estimate[2] == pytest.approx(f0, abs=0.02)


@pytest.mark.parametrize("kwargs,field", [
    (dict(b0=0.0, dt=1e-3, eso_bandwidth=10, kp=1, kd=1), "b0"),
    (dict(b0=1.0, dt=1e-3, kp=1, kd=1), "eso_gains"),
    (dict(b0=1.0, dt=1e-3, eso_bandwidth=10, kp=1, kd=1, controller_bandwidth=3), "controller_bandwidth"),
    (dict(b0=1.0, dt=-1e-3, eso_bandwidth=10, kp=1, kd=1), "sample time"),
    (dict(b0=1.0, dt=1e-3, eso_bandwidth=10, kp=-1, kd=1), "kp"),
])
def test_adrc_block_bad_arguments(kwargs, field):
    with pytest.raises(ParameterError, match=field):
        ADRC(**kwargs)


def test_zoh_observer_poles_are_the_mapped_continuous_poles():
    # Characteristic polynomials, not eigenvalues: a triple pole is ill-conditioned to compute.
    for p, poles in ((PAPER_ESO_GAINS, observer_poles(PAPER_ESO_GAINS)), (gains_from_bandwidth(80.0), [-80.0] * 3)):
        for T in (1e-3, 1e-2):
            Phi, Gam = discretise(p, T, "zoh")
            got = np.poly(error_matrix(Phi, Gam))
            want = np.real(np.poly(np.exp(np.asarray(poles) * T)))
            assert np.allclose(got, want, atol=1e-10)


def test_zoh_observer_is_exact_on_a_double_integrator_through_a_hold():
    """Started at the true state, the current observer never errs: its model is the exact
    discretisation of y'' = f + v with v held and f constant."""
    p = gains_from_bandwidth(30.0)
    T, f0, b = 0.02, -9.81, 2.0
    Phi, Gam = discretise(p, T, "zoh")
    xh = np.array([[1.0, 0.5, f0]])
    x = np.array([1.0, 0.5])
    for k in range(200):
        eso_correct(xh, Gam[None], 0, x[0])
        assert np.allclose(xh[0], [x[0], x[1], f0], atol=1e-9)
        u = math.sin(0.3 * k)
        eso_predict(xh, Phi[None], Gam[None], 0, b * u, x[0])
        a = f0 + b * u
        x = np.array([x[0] + x[1] * T + 0.5 * a * T * T, x[1] + a * T])


@pytest.mark.parametrize("rate", [1e4, 1e5, 1e6])
def test_zoh_correction_gain_tends_to_the_continuous_gains_at_high_rates(rate):
    """Lc ~ T (p1, p2, p3) as T -> 0, with no loss of precision up to the 1 MHz limit."""
    T = 1.0 / rate
    for p in (PAPER_ESO_GAINS, gains_from_bandwidth(80.0)):
        _, Gam = discretise(p, T, "zoh")
        assert np.allclose(Gam[:, 2] / (T * np.array(p)), 1.0, atol=3 * max(p[0], 80.0) * T)


GOOD = dict(b0=2.0, dt=1e-3, eso_bandwidth=30.0, kp=25.0, kd=10.0)


@pytest.mark.parametrize("change,field", [
    (dict(kp="5"), "kp"), (dict(kd="5"), "kd"), (dict(kp=True), "kp"), (dict(kp=math.nan), "kp"),
    (dict(kp=math.inf), "kp"), (dict(kd=0.0), "kd"), (dict(kp=None), "kp/kd"),
    (dict(b0="2"), "b0"), (dict(b0=True), "b0"), (dict(b0=math.inf), "b0"), (dict(b0=1e-320), "b0"),
    (dict(dt="1e-3"), "dt"), (dict(dt=math.nan), "dt"), (dict(dt=0.0), "dt"), (dict(dt=1e-200), "dt"),
    (dict(eso_bandwidth="30"), "eso_bandwidth"), (dict(eso_bandwidth=False), "eso_bandwidth"),
    (dict(eso_bandwidth=-1.0), "eso_bandwidth"), (dict(eso_bandwidth=1e103), "eso_bandwidth"),
    (dict(eso_bandwidth=None, eso_gains=(60, "1200", 8000)), "eso_gains"),
    (dict(eso_bandwidth=None, eso_gains="123"), "eso_gains"),
    (dict(eso_bandwidth=None, eso_gains=(1e200, 1e300, 1e300)), "eso_gains"),
    (dict(kp=None, kd=None, controller_bandwidth="4"), "controller_bandwidth"),
    (dict(kp=None, kd=None, controller_bandwidth=1e200), "controller_bandwidth"),
    (dict(u_limits=(math.nan, 1.0)), "u_limits"), (dict(u_limits=("a", "b")), "u_limits"),
    (dict(u_limits=(1.0, -1.0)), "u_limits"), (dict(u_limits=1.0), "u_limits"),
    (dict(discretisation="tustin"), "discretisation"),
])
def test_adrc_block_refuses_non_numbers_and_out_of_range_values(change, field):
    """kp="5" used to pass validation and then fail inside numba with a TypingError."""
    with pytest.raises(ParameterError) as e:
        ADRC(**{**GOOD, **change})
    assert e.value.field == field


def test_adrc_block_accepts_numpy_and_integer_numbers_and_stores_floats():
    c = ADRC(b0=np.float32(2.0), dt=np.float64(1e-3), eso_gains=np.array([90, 2700, 27000]), kp=np.int64(25), kd=10)
    assert c.eso_gains == (90.0, 2700.0, 27000.0)
    assert all(type(v) is float for v in (c.b0, c.dt, c.kp, c.kd))
    assert isinstance(c.update(np.float32(0.0), np.array(0.1)), float)


@pytest.mark.parametrize("arg", ["measurement", "reference", "reference_rate"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, "0.1", None])
def test_update_refuses_a_non_finite_input_and_leaves_the_state_alone(arg, bad):
    """One NaN measurement used to make every later output NaN with no error."""
    c = ADRC(**GOOD)
    for k in range(20):
        c.update(0.01 * k, 0.2)
    xh, est, u = c.xh.copy(), c.estimate, c.u
    kwargs = dict(measurement=0.2, reference=0.2, reference_rate=0.0)
    kwargs[arg] = bad
    with pytest.raises(ParameterError) as e:
        c.update(**kwargs)
    assert e.value.field == arg
    assert np.array_equal(c.xh, xh) and c.estimate == est and c.u == u
    assert math.isfinite(c.update(0.2, 0.2))


def test_update_refuses_a_non_finite_first_input_without_starting():
    c = ADRC(**GOOD)
    with pytest.raises(ParameterError, match="measurement"):
        c.update(math.nan, 0.0)
    assert not c._started and np.array_equal(c.xh, np.zeros((1, 3)))
    with pytest.raises(ParameterError, match="velocity"):
        c.reset(0.0, math.nan)


@pytest.mark.parametrize("b0", [0, 0.0, -0.0, math.nan, math.inf, 1e-320, "2", True])
def test_update_refuses_a_zero_or_non_finite_b0_override(b0):
    """update(b0=0) used to raise ZeroDivisionError."""
    c = ADRC(**GOOD)
    c.update(0.0, 0.1)
    xh = c.xh.copy()
    with pytest.raises(ParameterError) as e:
        c.update(0.0, 0.1, b0=b0)
    assert e.value.field == "b0"
    assert np.array_equal(c.xh, xh)


def test_b0_override_is_used_for_that_sample():
    a, b = ADRC(**GOOD), ADRC(**{**GOOD, "b0": 4.0})
    assert a.update(0.0, 0.1, b0=4.0) == b.update(0.0, 0.1)
    assert a.update(0.01, 0.1, b0=-2.0) != b.update(0.01, 0.1)


@pytest.mark.parametrize("wo", [1e103, 1e200, 1e4 * (1 + 1e-12), 1e-7, 0.0, -3.0, math.inf, math.nan, "20", True])
def test_bandwidths_out_of_range_are_refused_with_parameter_error(wo):
    """eso_bandwidth=1e103 used to make wo**3 raise OverflowError."""
    with pytest.raises(ParameterError) as e:
        gains_from_bandwidth(wo)
    assert e.value.field == "eso_bandwidth"
    with pytest.raises(ParameterError) as e:
        pd_from_bandwidth(wo)
    assert e.value.field == "controller_bandwidth"


def test_bandwidth_limits_and_the_field_argument():
    assert gains_from_bandwidth(MAX_BANDWIDTH) == (3e4, 3e8, 1e12)
    assert max(gains_from_bandwidth(MAX_BANDWIDTH)) <= MAX_ESO_GAIN
    discretise(gains_from_bandwidth(MAX_BANDWIDTH), 1e-6)  # the limits fit together
    assert pd_from_bandwidth(MAX_BANDWIDTH) == (1e8, 2e4)
    for fn in (gains_from_bandwidth, pd_from_bandwidth):
        with pytest.raises(ParameterError, match=r"^controller\.eso_bandwidth\.roll = ") as e:
            fn(1e103, field="controller.eso_bandwidth.roll")
        assert e.value.field == "controller.eso_bandwidth.roll" and "1e+04" in e.value.allowed


@pytest.mark.parametrize("p", [[1e200, 1e300, 1e300], [1e13, 1e13, 1.0], [1.0, 1.0, 1e300], [1e308, 1e308, 1e308],
                               [MAX_ESO_GAIN * (1 + 1e-15), 1e6, 1.0]])
def test_huge_eso_gains_are_refused_with_the_limit_in_the_message(p):
    """[1e200, 1e300, 1e300] used to pass Routh and raise ZeroDivisionError in discretise."""
    for method in ("zoh", "euler"):
        with pytest.raises(ParameterError, match="1e\\+12") as e:
            discretise(p, 1e-3, method)
        assert e.value.field == "controller.eso_gains"
    with pytest.raises(ParameterError, match="1e\\+12"):
        check_eso_gains(p, "x")


@pytest.mark.parametrize("p", [[1e-100, 1e-100, 1e-201], [1e-200, 1e-100, 1e-301], [1e-300, 1e-5, 1e-306],
                               [1e12, 1e12, 1e12], [1e12, 1e-6, 1e5], [3e4, 3e8, 1e12]])
@pytest.mark.parametrize("method", ["zoh", "euler"])
@pytest.mark.parametrize("T", [1e-6, 1e-3, 1.0, 1e6, 1e200])
def test_extreme_gains_either_discretise_or_are_refused_with_parameter_error(p, method, T):
    """The refusal path itself must not raise ZeroDivisionError/OverflowError (nor warn)."""
    with np.errstate(all="raise"):
        try:
            Phi, Gam = discretise(p, T, method)
        except ParameterError as e:
            assert e.field == "controller.eso_gains" and "spectral radius" in str(e)
        else:
            assert np.all(np.isfinite(Phi)) and np.all(np.isfinite(Gam))
            assert np.max(np.abs(np.linalg.eigvals(error_matrix(Phi, Gam)))) < 1


@pytest.mark.parametrize("T", [0.0, -1.0, 1e-7, 1e-300, math.nan, math.inf])
def test_sample_time_out_of_range_is_refused(T):
    with pytest.raises(ParameterError, match="sample time"):
        discretise(PAPER_ESO_GAINS, T)


@pytest.mark.parametrize("p", ["123", b"123", 5.0, None, {"p1": 1}, [1.0, 2.0], [1.0, 2.0, 3.0, 4.0], [True, 2.0, 1.0],
                               [1.0, None, 1.0], [1.0, math.nan, 1.0]])
def test_malformed_eso_gains_are_refused(p):
    with pytest.raises(ParameterError) as e:
        check_eso_gains(p, "controller.eso_gains.roll")
    assert e.value.field == "controller.eso_gains.roll"


def test_module_docstring_examples_run_as_written():
    res = doctest.testmod(qmadrc.adrc)
    assert res.attempted >= 3 and res.failed == 0
