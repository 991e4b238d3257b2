import pytest

from components.controllers import MAX_SAMPLES_PER_STEP, PID, SampleClock, SampleLimitError, pid_defaults
from components.parameters import ParameterError


@pytest.mark.parametrize("h", [1e-4, 1e-3, 5e-3, 3e-3, 7e-3])
def test_sample_instants_do_not_depend_on_the_communication_step(h):
    """A P controller fed r = t (the start of each communication step) holds u = r at its last sample, so
    its outputs show when it sampled: one sample per instant k*T_s in [0, 0.1), each taking the input of
    the communication step that contains it, h*floor(k*T_s/h), whatever h is."""
    import math
    ts = 5e-3
    pid = PID(pid_defaults(sample_time=ts, kp=1.0, ki=0.0, kd=0.0, u_offset=0.0, u_min=-1e9, u_max=1e9))
    seen = []
    n = 0
    while n * h < 0.1 - 1e-12:
        t = n * h
        before = len(seen)
        for _ in range(pid.clock.due(t, h)):
            seen.append(pid.sample({"r": t, "y": 0.0}))
        assert len(seen) - before <= math.ceil(h / ts) + 1
        n += 1
    covered = n * h                                              # the steps cover [0, n h)
    instants = [k * ts for k in range(100) if k * ts < covered - 1e-12]
    expected = [h * math.floor(tk / h + 1e-9) for tk in instants]
    assert seen == pytest.approx(expected, abs=1e-12)


def test_sample_clock_rejects_bad_period():
    with pytest.raises(ParameterError, match="sample_time"):
        SampleClock(0.0)


@pytest.mark.parametrize("ts", [1e-300, 1e-9])
def test_a_step_of_too_many_samples_is_refused_with_the_clock_unchanged(ts):
    """A sample time far below the step (1e-300 s in a 1 ms step: 1e297 samples) would loop for ever inside
    the step; past MAX_SAMPLES_PER_STEP the clock refuses, naming the sample time, and takes nothing."""
    clock = SampleClock(ts)
    with pytest.raises(SampleLimitError, match=r"sample_time = .* s asks for about .* samples in a 0.001 s"):
        clock.due(0.0, 1e-3)
    assert clock.k == 0


def test_the_sample_limit_is_the_last_count_allowed():
    ts = 1e-3 / MAX_SAMPLES_PER_STEP * 1.01          # just under the limit: taken, all of them
    clock = SampleClock(ts)
    assert clock.due(0.0, 1e-3) == 19802
    with pytest.raises(SampleLimitError):
        SampleClock(1e-3 / MAX_SAMPLES_PER_STEP / 1.01).due(0.0, 1e-3)


def test_pid_holds_between_samples_and_samples_on_its_grid():
    pid = PID(pid_defaults(kp=2.0, ki=0.0, sample_time=1e-3, u_min=-1e9, u_max=1e9))
    outputs = []
    for n in range(30):                     # communication step 1e-4, sample period 1e-3
        t = n * 1e-4
        y = t                               # the measurement ramps
        outputs.append(pid.advance(t, 1e-4, {"r": 1.0, "y": y}))
    for n, u in enumerate(outputs):
        k = n // 10                         # sample taken at t = k*1e-3
        assert u == pytest.approx(2.0 * (1.0 - k * 1e-3))


def test_pid_discrete_formula():
    kp, ki, kd, tf, ts = 0.5, 20.0, 0.01, 2e-3, 1e-3
    pid = PID(pid_defaults(kp=kp, ki=ki, kd=kd, derivative_filter=tf, sample_time=ts, u_min=-1e9, u_max=1e9))
    errors = [1.0, 0.8, 0.5, 0.1, -0.2]
    integral, deriv, prev = 0.0, 0.0, None
    for e in errors:
        u = pid.sample({"r": e, "y": 0.0})
        deriv = 0.0 if prev is None else (tf * deriv + kd * (e - prev)) / (tf + ts)
        assert u == pytest.approx(kp * e + integral + deriv)
        integral += ki * ts * e
        prev = e


def test_anti_windup_limits_the_integral():
    free = PID(pid_defaults(kp=0.0, ki=100.0, sample_time=1e-3, u_min=-1e9, u_max=1e9))
    clamped = PID(pid_defaults(kp=0.0, ki=100.0, sample_time=1e-3, u_min=-1.0, u_max=1.0, tracking_time=1e-3))
    for _ in range(200):
        free.sample({"r": 1.0, "y": 0.0})
        clamped.sample({"r": 1.0, "y": 0.0})
    assert clamped.u == 1.0
    assert free.state[0] > 10.0
    assert clamped.state[0] < 1.2         # tracks the limit instead of winding up
    for _ in range(3):                    # sign change: leaves saturation at once
        clamped.sample({"r": -1.0, "y": 0.0})
    assert clamped.u < 1.0


def test_pid_limits_checked():
    with pytest.raises(ParameterError, match="u_max"):
        PID(pid_defaults(u_min=1.0, u_max=-1.0))
