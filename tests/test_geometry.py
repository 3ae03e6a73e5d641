"""Pose conventions: Euler xyz (R = Rx Ry Rz) <-> quaternion wxyz <-> matrix, and applying poses."""

import math

import pytest
import torch

from scorepa_viz import geometry as g

SHAPES = [(), (5,), (3, 4), (2, 3, 2)]


def random_euler(shape, seed=0):
    gen = torch.Generator().manual_seed(seed)
    e = torch.rand(shape + (3,), generator=gen, dtype=torch.float64) * 2 - 1
    return e * torch.tensor([math.pi, math.pi / 2 * 0.99, math.pi], dtype=torch.float64)


def axis_rotation(axis: int, a: float) -> torch.Tensor:
    c, s = math.cos(a), math.sin(a)
    m = torch.eye(3, dtype=torch.float64)
    i, j = [(1, 2), (0, 2), (0, 1)][axis]
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    if axis == 1:  # Ry has the sine signs the other way round
        m[i, j], m[j, i] = s, -s
    return m


def same_quaternion(a, b, atol=1e-10):
    return torch.minimum((a - b).abs().amax(-1), (a + b).abs().amax(-1)).max() < atol


def test_euler_convention_is_rx_ry_rz():
    ex, ey, ez = 0.3, -0.7, 1.9
    expected = axis_rotation(0, ex) @ axis_rotation(1, ey) @ axis_rotation(2, ez)
    got = g.euler_to_matrix(torch.tensor([ex, ey, ez], dtype=torch.float64))
    assert torch.allclose(got, expected, atol=1e-12)


@pytest.mark.parametrize("shape", SHAPES)
def test_euler_matrix_round_trip(shape):
    e = random_euler(shape)
    assert torch.allclose(g.matrix_to_euler(g.euler_to_matrix(e)), e, atol=1e-9)


@pytest.mark.parametrize("shape", SHAPES)
def test_quaternion_matrix_round_trip_sign_invariant(shape):
    q = torch.randn(shape + (4,), dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    q = q / q.norm(dim=-1, keepdim=True)
    assert same_quaternion(g.matrix_to_quaternion(g.quaternion_to_matrix(q)), q)


@pytest.mark.parametrize("shape", SHAPES)
def test_euler_to_quaternion_agrees_with_matrices(shape):
    e = random_euler(shape, seed=2)
    assert torch.allclose(g.quaternion_to_matrix(g.euler_to_quaternion(e)), g.euler_to_matrix(e), atol=1e-12)


def test_matrices_are_proper_rotations():
    r = g.euler_to_matrix(random_euler((50,), seed=3))
    eye = torch.eye(3, dtype=torch.float64).expand(50, 3, 3)
    assert torch.allclose(r.transpose(-1, -2) @ r, eye, atol=1e-12)
    assert torch.allclose(torch.linalg.det(r), torch.ones(50, dtype=torch.float64), atol=1e-12)


def test_gimbal_lock_still_round_trips_the_rotation():
    e = torch.tensor([[0.4, math.pi / 2, -0.3], [1.0, -math.pi / 2, 0.2]], dtype=torch.float64)
    r = g.euler_to_matrix(e)
    assert torch.allclose(g.euler_to_matrix(g.matrix_to_euler(r)), r, atol=1e-9)


@pytest.mark.parametrize("shape", [(4,), (2, 3)])
def test_pose6_and_pose7_move_points_identically(shape):
    gen = torch.Generator().manual_seed(4)
    pose6 = torch.cat([torch.randn(shape + (3,), dtype=torch.float64, generator=gen), random_euler(shape, 5)], -1)
    pts = torch.randn(shape + (7, 3), dtype=torch.float64, generator=gen)
    a = g.apply_pose6(pose6, pts)
    b = g.apply_pose7(g.pose6_to_pose7(pose6), pts)
    assert torch.allclose(a, b, atol=1e-12)
    assert torch.allclose(g.pose7_to_pose6(g.pose6_to_pose7(pose6)), pose6, atol=1e-9)


def test_points_are_column_vectors_rotated_then_translated():
    pose7 = torch.tensor([1.0, 2.0, 3.0, math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)], dtype=torch.float64)
    p = torch.tensor([[1.0, 0.0, 0.0]], dtype=torch.float64)  # 90 degrees about z: x -> y
    assert torch.allclose(g.apply_pose7(pose7, p), torch.tensor([[1.0, 3.0, 3.0]], dtype=torch.float64), atol=1e-12)


@pytest.mark.parametrize("fn,bad", [
    (g.euler_to_matrix, torch.zeros(2, 4)),
    (g.quaternion_to_matrix, torch.zeros(2, 3)),
    (g.matrix_to_quaternion, torch.zeros(2, 3, 4)),
    (g.matrix_to_euler, torch.zeros(3)),
    (g.pose6_to_pose7, torch.zeros(2, 7)),
])
def test_bad_shapes_raise_value_error(fn, bad):
    with pytest.raises(ValueError):
        fn(bad)
