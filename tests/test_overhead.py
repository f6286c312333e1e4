"""The cheaper paths of a right-hand side give the numbers of the plain ones, bit for bit.

The bead forces and the per-element Hessians of all element forces come from one kernel launch
each (``forces.total``, ``forces.total_jacobian``), and the Hessians are scattered onto the
beads with ``np.bincount``; they must add the same terms in the same order as one force at a
time and ``np.einsum`` + ``np.add.at`` did, so that trajectories do not change
(``tests/test_bitwise.py`` holds them).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ring

from tiloop.model import forces as F

N, K, L0, A = 10, 250.0, 1.01, 3.0


def every_force(closed: bool) -> list[F.Force]:
    """One force of every class, in the order a system sums them (contact acting within
    0.01 d)."""
    return [
        F.FENE(N, closed, K, L0),
        F.HarmonicStretching(N, closed, K, L0),
        F.HarmonicBending(N, closed, A, L0),
        F.KratkyPorod(N, closed, A, L0),
        F.HarmonicLocalBending(N, closed, A, L0),
        F.Gravity(N),
        F.SoftRepulsion(N, closed, 5.0, 2.4),
        F.Contact(N, closed, 1.0, 0.01),
    ]


def shapes(count: int = 12, pinch: bool = False) -> list[np.ndarray]:
    """A ring of N beads, crumpled a little more each time within the FENE range; with
    ``pinch``, a hairpin instead, two rows of beads whose facing pairs are within contact range
    (positions (N, 3) [d])."""
    rng = np.random.default_rng(3)
    half = np.arange(N // 2)
    out = []
    for k in range(count):
        if pinch:
            gap = 0.002 + 0.007 * k / count
            row = np.stack([L0 * half, np.zeros(N // 2), np.zeros(N // 2)], axis=1)
            r = np.concatenate([row, row[::-1] + [0.0, 1.0 + gap, 0.0]])
            r += rng.normal(scale=1e-4, size=(N, 3))
        else:
            r = ring(N) + rng.normal(scale=0.002 * (k + 1) / count, size=(N, 3))
        out.append(r)
    return out


def cases(closed: bool) -> list[tuple[list[F.Force], np.ndarray]]:
    """Forces and a shape: every force on the rings; those without a bond-length domain (FENE
    left out) on the pinched rings, where the contact acts."""
    forces = every_force(closed)
    pinched = [f for f in every_force(closed) if not isinstance(f, F.FENE)]
    return [(forces, r) for r in shapes()] + [(pinched, r) for r in shapes(pinch=True)]


def jacobian_reference(force: F.Force, r: np.ndarray) -> np.ndarray:
    """The per-element Hessians mapped with einsum and scattered with np.add.at, (3N, 3N)."""
    _, _, hess = force._terms(r, True)
    e, v, p = len(force.elements), len(force.local), force.elements.shape[1]
    h = hess.reshape(e, v, 3, v, 3)
    per_bead = np.einsum("vp,wq,evawb->epaqb", force.local, force.local, h)
    idx = (3 * force.elements[:, :, None] + np.arange(3)).reshape(e, -1)
    out = np.zeros((3 * N, 3 * N))
    np.add.at(out, (idx[:, :, None], idx[:, None, :]), -per_bead.reshape(e, 3 * p, 3 * p))
    return out


@pytest.mark.parametrize("closed", [True, False])
def test_total_is_the_sum_in_list_order_bit_for_bit(closed, arch):
    for forces, r in cases(closed):
        plain = sum((f.forces(r) for f in forces), np.zeros((N, 3)))
        assert F.total(forces, r).tobytes() == plain.tobytes()
        assert len({f.evaluations["forces"] for f in forces}) == 1  # each counted once a call
    contact = cases(closed)[-1][0][-1]
    assert np.abs(contact.forces(shapes(pinch=True)[0])).max() > 1.0  # it acts


@pytest.mark.parametrize("closed", [True, False])
def test_total_jacobian_is_the_sum_in_list_order_bit_for_bit(closed, arch):
    for forces, r in cases(closed):
        plain = sum((f.jacobian(r) for f in forces), np.zeros((3 * N, 3 * N)))
        assert F.total_jacobian(forces, r).tobytes() == plain.tobytes()
        assert len({f.evaluations["jacobian"] for f in forces}) == 1  # each counted once a call


def test_total_of_one_force_and_of_none():
    r = shapes()[-1]
    fene = F.FENE(N, True, K, L0)
    assert F.total([fene], r).tobytes() == fene.forces(r).tobytes()
    assert not F.total([], r).any() and not F.total_jacobian([], r).any()
    two = np.stack([r[0], r[0] + [L0, 0.0, 0.0]])  # an open dimer has no angle to bend
    bending = F.HarmonicBending(2, False, A, L0)
    assert len(bending.elements) == 0 and not F.total([bending], two).any()
    assert not F.total_jacobian([bending], two).any()


def test_total_raises_the_first_error_in_list_order():
    r = shapes(pinch=True)[0]
    r[7] = r[2] + [0.0, 0.9, 0.0]  # beads 2 and 7 overlap
    r[1] = r[0] + [0.6, 0.0, 0.0]  # bond 0 too short
    fene, contact = F.FENE(N, True, K, L0), F.Contact(N, True, 1.0, 0.01)
    for total in (F.total, F.total_jacobian):
        with pytest.raises(F.FENERangeError, match="bond 0"):
            total([fene, contact], r)
        with pytest.raises(F.ContactOverlapError, match="beads 2 and 7"):
            total([contact, fene], r)
        with pytest.raises(ValueError, match="positions must have 10 beads"):
            total([fene], r[:-1])


@pytest.mark.parametrize("closed", [True, False])
def test_jacobian_scatter_matches_einsum_and_add_at_bit_for_bit(closed, arch):
    for forces, r in cases(closed):
        for force in forces:
            if len(getattr(force, "elements", ())):
                reference = jacobian_reference(force, r)
                assert force.jacobian(r).tobytes() == reference.tobytes(), force.name
