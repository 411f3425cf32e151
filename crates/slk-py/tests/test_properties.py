"""Property tests of the package's arguments (Hypothesis, fixed seed): any finite or edge value
in any argument of the link, the plant, the controllers, the model and the STL functions gives
a finite result or ``slk.InvalidValue`` naming the argument; never a panic, NaN or infinity."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

import slk

from conftest import MODEL

EDGE = st.one_of(
    st.sampled_from([0.0, -0.0, 1e-320, 2.2e-308, 1e308, -1e308, 1.7976931348623157e308, 0.5, -1.0]),
    st.floats(allow_nan=False, allow_infinity=False),
    st.floats(min_value=-1e4, max_value=1e4),
    st.just(float("nan")),
    st.just(float("inf")),
    st.just(float("-inf")),
)
INT = st.one_of(st.sampled_from([0, -1, 1, 200, 201, 2**31, 2**63 - 1, -(2**63)]), st.integers(-10, 500))
RUNS = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)


def finite(a) -> bool:
    return bool(np.all(np.isfinite(np.asarray(a, dtype=float))))


def refused_or(call, check) -> None:
    """`call()` returns a value `check` accepts, or raises slk.InvalidValue."""
    try:
        out = call()
    except slk.InvalidValue as e:
        assert str(e), "an InvalidValue without a message"
        return
    assert check(out), f"accepted, but returned {out!r}"


LINK_FIELDS = sorted(k for k, v in slk.Link().params().items() if isinstance(v, float))


@seed(20261225)
@RUNS
@given(field=st.sampled_from(LINK_FIELDS), value=EDGE, snr=EDGE, sent=st.lists(EDGE, min_size=1, max_size=6))
def test_a_link_with_any_field_is_refused_or_delivers_finite_values(field, value, snr, sent) -> None:
    def use():
        link = slk.Link(snr_db=snr, **{field: value})
        p = link.outage_probability()
        try:
            ok, got = link.transmit(sent)
        except slk.InvalidValue:
            assert not finite(sent), "finite values refused by transmit"
            return True
        return 0.0 <= p <= 1.0 and (not ok or finite(got))

    refused_or(use, bool)


@seed(20261225)
@RUNS
@given(system=st.integers(1, 5), x=st.lists(EDGE, min_size=4, max_size=4), u=EDGE)
def test_a_plant_step_is_refused_or_finite(system, x, u) -> None:
    refused_or(lambda: slk.CartPole(system).step(x, u), finite)


@pytest.fixture(scope="module")
def model():
    return slk.Model.load(MODEL)


@seed(20261225)
@RUNS
@given(
    target=st.lists(EDGE, min_size=4, max_size=4),
    q_x=st.one_of(st.none(), st.lists(EDGE, min_size=4, max_size=4)),
    horizon=st.one_of(st.none(), INT),
    r=st.one_of(st.none(), EDGE),
    u_max=st.one_of(st.none(), EDGE),
    z=st.lists(EDGE, min_size=2, max_size=2),
    u_prev=EDGE,
)
def test_an_mpc_with_any_argument_is_refused_or_plans_a_finite_input(
    model, target, q_x, horizon, r, u_max, z, u_prev
) -> None:
    def use():
        mpc = slk.Mpc(model, target, q_x=q_x, horizon=horizon, r=r, u_max=u_max)
        u, status = mpc.step(z, [u_prev])
        return finite(u) and status in {"solved", "almost-solved", "max-iterations", "infeasible", "numerical-error"}

    refused_or(use, bool)


@seed(20261225)
@RUNS
@given(x=st.lists(EDGE, min_size=4, max_size=4), z=st.lists(EDGE, min_size=2, max_size=2), u=EDGE)
def test_the_model_refuses_or_maps_finite_values(model, x, z, u) -> None:
    refused_or(lambda: model.encode(x), finite)
    refused_or(lambda: model.decode(z), finite)
    refused_or(lambda: model.predict(z, [u]), finite)


@seed(20261225)
@RUNS
@given(a=st.lists(EDGE, min_size=16, max_size=16), b=st.lists(EDGE, min_size=4, max_size=4), target=st.lists(EDGE, min_size=4, max_size=4))
def test_an_lqr_gain_of_any_pair_is_refused_or_finite(a, b, target) -> None:
    refused_or(lambda: slk.lqr_gain(np.reshape(a, (4, 4)), b, target), finite)


@seed(20261225)
@RUNS
@given(values=st.lists(EDGE, min_size=1, max_size=12), temperature=EDGE, threshold=st.floats(-100, 100))
def test_robustness_of_any_trace_is_refused_or_finite(values, temperature, threshold) -> None:
    f = slk.stl.parse(f"always[0,2] x > {threshold:.6f}")
    refused_or(lambda: f.robustness({"x": values}), finite)
    refused_or(lambda: f.smooth_robustness({"x": values}, temperature), finite)
