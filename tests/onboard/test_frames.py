"""The frame conversions against SciPy's rotations (the reference they are written to match)."""

import numpy as np
from scipy.spatial.transform import Rotation

from onboard.vehicle.frames import quaternion_wxyz, rotation_from_wxyz


def test_quaternions_are_scipys_both_ways():
    rotations = Rotation.random(2000, random_state=1)
    # the branches of the conversion: the identity, half turns about each axis, near-half turns
    special = Rotation.from_rotvec([[0, 0, 0], [np.pi, 0, 0], [0, np.pi, 0], [0, 0, np.pi],
                                    [np.pi - 1e-6, 1e-3, 0], [0, 1e-3, np.pi - 1e-6]])
    for r in list(rotations) + list(special):
        x, y, z, w = Rotation.from_matrix(r.as_matrix()).as_quat()
        q = quaternion_wxyz(r.as_matrix())
        np.testing.assert_allclose(q, [w, x, y, z], atol=1e-12)
        np.testing.assert_allclose(rotation_from_wxyz(q), r.as_matrix(), atol=1e-12)


def test_a_quaternion_is_normalised_before_it_becomes_a_matrix():
    R = rotation_from_wxyz(np.array([2.0, 0.0, 0.0, 2.0]))  # 90° about z, length 2√2
    np.testing.assert_allclose(R, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
