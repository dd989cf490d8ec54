"""The identities of the laws beyond the paper's (derive/verify_laws.py): proved symbolically,
checked numerically by `vsgen verify`'s own checker, and able to fail (a mutated Θ)."""
from __future__ import annotations

import pytest
import symengine as se

from vsgen.derive import verify, verify_laws
from vsgen.derive.geometry import CONFIGURATIONS
from vsgen.derive.identities import Identity, clear_affine
from vsgen.derive.model import Model
from vsgen.derive.symbols import expand_matrix

pytestmark = pytest.mark.integration   # builds the model and expands 120-term sums


@pytest.fixture(scope="module")
def model() -> Model:
    return Model(CONFIGURATIONS["camera_in_hand"], 4)


def test_the_laws_identities_are_proved_and_hold_numerically(model):
    ids = verify_laws.law_identities(model)
    assert [i.key for i in ids] == ["recorded_null", "prediction_on_ray", "gauge_tangent"]
    assert all(verify.prove(i) for i in ids)
    rows = [r for r in verify.check_model(model, n_states=5)
            if r.identity in {i.identity for i in ids}]
    assert len(rows) == 6 and all(r.passed for r in rows), rows


def test_recorded_null_fails_for_a_vector_off_the_ray(model):
    # mutation: one entry of Θ doubled; W̄(p)Θ' no longer vanishes, the proof must fail
    theta = list(model.param.theta())
    j = next(j for j in range(model.p) if any(model.Wbar[r, j] != 0 for r in range(8)))
    theta[j] = 2 * theta[j]
    Wt = expand_matrix(model.Wbar * se.DenseMatrix(model.p, 1, theta))
    num, z = model.numerators, model.z
    cleared = [clear_affine(Wt[r], [model.s.p_hat[r]], [num[r // 2][r % 2]], z[r // 2])
               for r in range(8)]
    assert not verify.prove(Identity("mutant", "", "", [], [], cleared))
