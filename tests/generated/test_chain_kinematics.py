"""The generated chain kinematics (C, CasADi and numpy routes) against the numpy truth of
runtime/model/kinematics for DH, modified-DH with base and tool, and random chains."""
from __future__ import annotations

import numpy as np
import pytest

from vsgen.errors import BackendError
from vsgen.runtime.backends import load_backend
from vsgen.runtime.model import kinematics
from vsgen.runtime.model.kinematics import DH, Chain
from vsgen.runtime.model.robots import ARMS

TOL = 1e-12


def random_rigid(rng: np.random.Generator) -> np.ndarray:
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q @ np.diag(np.sign(np.diag(R)))
    if np.linalg.det(Q) < 0:
        Q[:, 0] = -Q[:, 0]
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Q, rng.uniform(-0.4, 0.4, 3)
    return T


def random_chain(n: int, seed: int) -> Chain:
    rng = np.random.default_rng(seed)
    return Chain(pre=np.array([random_rigid(rng) for _ in range(n)]),
                 post=np.array([random_rigid(rng) for _ in range(n)]),
                 offset=rng.uniform(-np.pi, np.pi, n))


def random_mdh(n: int, seed: int) -> DH:
    rng = np.random.default_rng(seed)
    return DH(a=rng.uniform(-0.3, 0.3, n), d=rng.uniform(-0.3, 0.3, n),
              alpha=rng.uniform(-np.pi, np.pi, n), offset=rng.uniform(-1, 1, n), modified=True,
              base=random_rigid(rng), tool=random_rigid(rng))


SIX = {"puma560": ARMS["puma560"], "ur5": ARMS["ur5"], "mdh_base_tool": random_mdh(6, 3),
       "random_chain": random_chain(6, 4)}


@pytest.fixture(scope="module", params=["c", "casadi", "numpy"])
def backend(request):
    return load_backend("camera_in_hand", request.param)


@pytest.mark.parametrize("name", sorted(SIX))
def test_generated_kinematics_equal_the_numpy_truth(backend, name):
    arm = SIX[name]
    rng = np.random.default_rng(7)
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, 6)
        R, x = backend.fkine(q, arm)
        R0, x0 = kinematics.fkine(q, arm)
        assert np.max(np.abs(R - R0)) <= TOL and np.max(np.abs(x - x0)) <= TOL
        J = backend.jacob0(q, arm)
        assert J.shape == (6, 6)
        assert np.max(np.abs(J - kinematics.jacob0(q, arm))) <= TOL


def test_dh_and_its_chain_give_the_same_generated_kinematics(backend):
    arm = random_mdh(6, 11)
    q = np.linspace(-1.0, 1.2, 6)
    a, b = backend.fkine(q, arm), backend.fkine(q, kinematics.chain_of(arm))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_modified_dh_is_not_read_as_standard(backend):
    """The same numbers as a modified table give another pose: the convention reaches the code."""
    mdh = random_mdh(6, 5)
    std = DH(a=mdh.a, d=mdh.d, alpha=mdh.alpha, offset=mdh.offset, base=mdh.base, tool=mdh.tool)
    q = np.full(6, 0.3)
    assert np.max(np.abs(backend.fkine(q, mdh)[1] - backend.fkine(q, std)[1])) > 1e-3


def test_jacobian_is_the_derivative_of_fkine(backend):
    arm = random_chain(6, 9)
    q, dq, h = np.full(6, 0.2), np.random.default_rng(1).normal(size=6), 1e-6
    x_p, x_m = backend.fkine(q + h * dq, arm)[1], backend.fkine(q - h * dq, arm)[1]
    assert np.max(np.abs((x_p - x_m) / (2 * h) - backend.jacob0(q, arm)[:3] @ dq)) < 1e-8


def test_wrong_number_of_joints_is_refused(backend):
    with pytest.raises(BackendError, match="7 joints, the generated code is for 6"):
        backend.fkine(np.zeros(7), ARMS["panda"])
    with pytest.raises(BackendError, match="DH table or a Chain"):
        backend.fkine(np.zeros(6), {"a": [0.0] * 6})
