"""The body spec: structure from the issue, masses from geometry checked by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mhc.humanoid import spec


def test_structure():
    assert len(spec.BODY_NAMES) == 15 and spec.PARENTS == (-1, 0, 1, 1, 3, 4, 1, 6, 7, 0, 9, 10, 0, 12, 13)
    assert spec.NUM_DOFS == 28 and len(spec.dof_names()) == 28
    gains = {j.name: (j.kp, j.kd) for j in spec.JOINTS}
    assert gains["abdomen"] == (1000, 100) and gains["neck"] == (100, 10) and gains["right_knee"] == (500, 50)


def test_sphere_mass_and_inertia_by_hand():
    head = spec.mass_properties("head")
    mass = 1081.0 * 4 / 3 * math.pi * 0.095**3
    assert head.mass == pytest.approx(mass)
    assert np.allclose(head.com, [0, 0, 0.175])
    assert np.allclose(np.diag(head.inertia), 0.4 * mass * 0.095**2)


def test_capsule_mass_by_hand():
    arm = spec.mass_properties("right_upper_arm")
    r, length = 0.045, 0.18
    assert arm.mass == pytest.approx(982.0 * (math.pi * r**2 * length + 4 / 3 * math.pi * r**3))
    assert np.allclose(arm.com, [0, 0, -0.14])


def test_unknown_body_lists_valid_names():
    with pytest.raises(ValueError, match="valid bodies: pelvis"):
        spec.body_index("tail")
