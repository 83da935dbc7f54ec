"""Ellipse and circle barriers: the paper's A, B, c identities, derivatives, validation."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from manway.errors import GeometryError
from manway.geometry import Manway
from manway.safety import (
    GAIT_ELLIPSE_AXES_M,
    PATH_ELLIPSE_AXES_M,
    CircleBarrier,
    EllipseBarrier,
    paper_barriers,
)

coords = st.floats(-5.0, 5.0)
lengths = st.floats(0.05, 3.0)
angles = st.floats(-2 * math.pi, 2 * math.pi)
ellipses = st.builds(
    EllipseBarrier, st.tuples(coords, coords).map(np.array), lengths, lengths, angles
)
points = st.tuples(coords, coords).map(np.array)


@settings(max_examples=200, deadline=None)
@given(ellipses, points)
def test_expanded_form_equals_centred_form(barrier, p):
    # h = x^T A x + B x + c is the paper's expansion of (x - x_bar)^T A (x - x_bar) - 1.
    d = p - barrier.center
    centred = d @ barrier.A @ d - 1.0
    expanded = p @ barrier.A @ p + barrier.B @ p + barrier.c
    scale = 1.0 + abs(p @ barrier.A @ p) + abs(barrier.c)
    assert barrier.B.shape == (2,)
    assert abs(expanded - centred) <= 1e-10 * scale
    assert abs(barrier.h(p) - centred) <= 1e-10 * scale


@settings(max_examples=200, deadline=None)
@given(ellipses)
def test_A_is_symmetric_positive_definite_with_eigenvalues_inverse_squared_axes(barrier):
    A = barrier.A
    assert np.array_equal(A, A.T)
    eig = np.linalg.eigvalsh(A)
    expected = np.sort([1.0 / barrier.a**2, 1.0 / barrier.b**2])
    np.testing.assert_allclose(eig, expected, rtol=1e-9)
    assert eig[0] > 0.0
    # Independent construction: A = R diag(1/a^2, 1/b^2) R^T, a along the rotated x axis.
    c, s = math.cos(barrier.theta), math.sin(barrier.theta)
    R = np.array([[c, -s], [s, c]])
    np.testing.assert_allclose(
        A, R @ np.diag([1 / barrier.a**2, 1 / barrier.b**2]) @ R.T, rtol=1e-9, atol=1e-12
    )


@settings(max_examples=200, deadline=None)
@given(ellipses, points)
def test_ellipse_gradient_and_hessian_match_finite_differences(finite_difference, barrier, p):
    grad = barrier.grad(p)
    fd = finite_difference(barrier.h, p)[0]
    np.testing.assert_allclose(grad, fd, rtol=1e-5, atol=1e-5 * (1 + np.abs(grad).max()))
    np.testing.assert_allclose(barrier.hessian, finite_difference(barrier.grad, p), atol=1e-6)
    np.testing.assert_allclose(barrier.hessian, 2 * barrier.A)


@settings(max_examples=200, deadline=None)
@given(st.tuples(coords, coords).map(np.array), lengths, points)
def test_circle_keeps_inside_and_derivatives(finite_difference, center, radius, p):
    barrier = CircleBarrier(center, radius)
    assert barrier.h(center) == pytest.approx(1.0)
    on_wall = center + radius * np.array([math.cos(1.0), math.sin(1.0)])
    assert barrier.h(on_wall) == pytest.approx(0.0, abs=1e-12)
    assert barrier.h(center + 1.1 * (on_wall - center)) < 0.0
    fd = finite_difference(barrier.h, p)[0]
    np.testing.assert_allclose(barrier.grad(p), fd, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(barrier.hessian, -2 / radius**2 * np.eye(2))


def test_from_manway_uses_beta_half_sides_and_yaw():
    manway = Manway(center=(0.4, 0.2), size_x=0.381, size_y=0.56, yaw=0.3)
    barrier = EllipseBarrier.from_manway(manway, beta=1.2)
    assert barrier.a == pytest.approx(1.2 * 0.381 / 2)
    assert barrier.b == pytest.approx(1.2 * 0.56 / 2)
    assert barrier.theta == 0.3
    np.testing.assert_allclose(barrier.center, [0.4, 0.2])
    # beta = sqrt(2) is the smallest ellipse through all four corners; smaller leaves them out.
    corners = manway.vertices()
    np.testing.assert_allclose(
        EllipseBarrier.from_manway(manway, math.sqrt(2)).h(corners), 0, atol=1e-12
    )
    assert np.all(EllipseBarrier.from_manway(manway, 1.3).h(corners) > 0)


def test_paper_barriers_are_centred_on_the_manway_with_the_papers_axes():
    h_path, h_gait = paper_barriers()
    assert (h_path.a, h_path.b) == PATH_ELLIPSE_AXES_M == (0.19, 0.31)
    assert (h_gait.a, h_gait.b) == GAIT_ELLIPSE_AXES_M == (0.49, 0.88)
    np.testing.assert_allclose(h_path.center, [0.5, 0.0])
    assert h_path.h(np.array([0.0, 0.0])) > h_gait.h(np.array([0.0, 0.0])) > 0.0


@pytest.mark.parametrize(
    ("kwargs", "field", "shown"),
    [
        ({"center": [0, 0], "a": 0.0, "b": 1.0}, "ellipse.a", "0.0"),
        ({"center": [0, 0], "a": -1.0, "b": 1.0}, "ellipse.a", "-1.0"),
        ({"center": [0, 0], "a": math.nan, "b": 1.0}, "ellipse.a", "nan"),
        ({"center": [0, 0], "a": 1.0, "b": math.inf}, "ellipse.b", "inf"),
        ({"center": [0, 0], "a": True, "b": 1.0}, "ellipse.a", "True"),
        ({"center": [math.nan, 0], "a": 1.0, "b": 1.0}, "ellipse.center[0]", "nan"),
        ({"center": [0, 0, 0], "a": 1.0, "b": 1.0}, "ellipse.center", "(3,)"),
        ({"center": [0, 0], "a": 1.0, "b": 1.0, "theta": math.inf}, "ellipse.theta", "inf"),
    ],
)
def test_bad_ellipse_raises_geometry_error_naming_field_and_value(kwargs, field, shown):
    with pytest.raises(GeometryError) as excinfo:
        EllipseBarrier(**kwargs)
    assert isinstance(excinfo.value, ValueError)
    message = str(excinfo.value)
    assert message.startswith(field) and shown in message.split("Got")[-1]


def test_bad_beta_and_circle_raise():
    with pytest.raises(GeometryError, match=r"ellipse\.beta.*-1"):
        EllipseBarrier.from_manway(Manway(), -1.0)
    with pytest.raises(GeometryError, match=r"circle\.radius.*0"):
        CircleBarrier([0, 0], 0.0)
    with pytest.raises(GeometryError, match=r"circle\.center"):
        CircleBarrier([0, math.inf], 1.0)


@settings(max_examples=200, deadline=None)
@given(ellipses, st.floats(0.0, 0.95), angles, angles)
def test_a_ray_from_inside_leaves_the_ellipse_on_its_boundary(barrier, depth, at, heading):
    # A point inside: the centre moved toward a boundary point by `depth` of the way.
    ct, st_ = math.cos(at), math.sin(at)
    local = np.array([barrier.a * ct, barrier.b * st_]) * depth
    rot = np.array(
        [
            [math.cos(barrier.theta), -math.sin(barrier.theta)],
            [math.sin(barrier.theta), math.cos(barrier.theta)],
        ]
    )
    p = barrier.center + rot @ local
    u = np.array([math.cos(heading), math.sin(heading)])
    s = barrier.exit_distance(p, 3.0 * u)
    assert s > 0.0
    assert barrier.h(p + s * u) == pytest.approx(0.0, abs=1e-9)
    # Just short of it the ray is still inside, just past it outside.
    assert barrier.h(p + 0.99 * s * u) < 0.0 < barrier.h(p + 1.01 * s * u)


def test_exit_distance_of_a_circle_and_of_a_missed_ellipse():
    circle = EllipseBarrier(np.array([1.0, 2.0]), 0.5, 0.5)
    assert circle.exit_distance(np.array([1.0, 2.0]), np.array([0.0, -2.0])) == pytest.approx(0.5)
    # From the centre along the major axis of a turned ellipse: the semi-axis.
    turned = EllipseBarrier(np.zeros(2), 0.6, 0.3, math.pi / 2)
    assert turned.exit_distance(np.zeros(2), np.array([0.0, 1.0])) == pytest.approx(0.6)
    # A ray outside that passes the ellipse by has no exit.
    assert circle.exit_distance(np.array([0.0, 0.0]), np.array([1.0, 0.0])) == -math.inf
    with pytest.raises(GeometryError, match="direction"):
        circle.exit_distance(np.zeros(2), np.zeros(2))
    with pytest.raises(GeometryError):
        circle.exit_distance(np.array([math.nan, 0.0]), np.array([1.0, 0.0]))
