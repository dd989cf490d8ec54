"""The runtime's numpy truth (DH kinematics, projection) is written independently of the
derivation on purpose: the plant of the simulator and the oracle for the generated robot and
pixel functions. Both must agree with the generated code on every backend."""
import numpy as np
import pytest

from vsgen.derive.sampling import random_A_bar, random_rotation
from vsgen.runtime.backends import load_backend
from vsgen.runtime.model import camera, kinematics


@pytest.mark.parametrize("cfg", ["camera_in_hand", "fixed_camera"])
@pytest.mark.parametrize("backend", ["c", "casadi"])
def test_generated_kinematics_and_pixels_match_the_numpy_truth(cfg, backend):
    be = load_backend(cfg, backend)
    rng = np.random.default_rng(3)
    dh = kinematics.PUMA560
    for _ in range(30):
        q = rng.uniform(-np.pi, np.pi, 6)
        R, x = kinematics.fkine(q, dh)
        Rg, xg = be.fkine(q, dh)
        assert np.allclose(Rg, R, atol=1e-14) and np.allclose(xg, x, atol=1e-14)
        assert np.allclose(be.jacob0(q, dh), kinematics.jacob0(q, dh), atol=1e-14)
        A, Rc = random_A_bar(rng), random_rotation(rng)
        p_c, x_p = rng.uniform(-0.3, 0.3, 3), rng.uniform(-1, 1, (3, 4))
        p, z = camera.project(cfg, A, Rc, p_c, x_p, R, x)
        pg, zg = be.pixels(A, Rc, p_c, x_p, R, x)
        scale = np.max(np.abs(p))
        assert np.max(np.abs(pg - p)) <= 1e-12 * scale and np.allclose(zg, z, atol=1e-14)
