import numpy as np

from wam.geometry.rotation import matrix_to_rpy, quaternion_from_rpy, quaternion_to_matrix, rotation_matrices


def test_quaternion_and_matrix_agree_and_invert():
    rng = np.random.default_rng(3)
    for roll, pitch, yaw in rng.uniform([-3, -1.5, -3], [3, 1.5, 3], size=(20, 3)):
        r = rotation_matrices(yaw, pitch, roll)
        np.testing.assert_allclose(quaternion_to_matrix(np.array(quaternion_from_rpy(roll, pitch, yaw))), r,
                                   atol=1e-12)
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(matrix_to_rpy(r), (roll, pitch, yaw), atol=1e-9)


def test_positive_pitch_tilts_forward_axis_down():
    x = rotation_matrices(0.0, 0.3, 0.0) @ np.array([1.0, 0.0, 0.0])
    assert x[2] < 0 and abs(x[1]) < 1e-15
