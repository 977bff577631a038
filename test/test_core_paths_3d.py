# Copyright 2026 continuum_control maintainers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""The 3-D reference paths and their deviation measures (docs/METHOD.md section 9)."""
from continuum_control.core import robot
from continuum_control.core.params import validate
from continuum_control.core.paths import make_path, path_for, PathError, rotation_rpy
import numpy as np
import pytest

R, SP = 0.08, 0.0005


def test_the_planar_paths_are_the_planar_shapes_in_the_cross_section_plane():
    for shape in ('circle', 'pentagon', 'square', 'figure_eight'):
        flat = make_path(shape, R, SP)
        sp = make_path(shape, R, SP, task_space='spatial')
        assert sp.points.shape == (len(flat.points), 3)
        np.testing.assert_array_equal(sp.points[:, :2], flat.points)
        np.testing.assert_array_equal(sp.points[:, 2], 0.0)


def test_roll_90_puts_a_path_in_the_planar_robots_bending_plane():
    flat = make_path('square', R, SP)
    sp = make_path('square', R, SP, task_space='spatial', rotation=(90.0, 0.0, 0.0))
    np.testing.assert_allclose(sp.points, robot.to_xyz(flat.points, robot.PLANAR), atol=0)
    np.testing.assert_allclose(sp.vertices, robot.to_xyz(flat.vertices, robot.PLANAR), atol=0)


def test_the_spatial_circle_deviation_is_exact():
    c = np.array([0.01, -0.02, -0.03])
    p = make_path('circle', R, SP, task_space='spatial', center=c,
                  rotation=(20.0, -35.0, 50.0))
    assert np.max(p.deviation(p.points)) < 1e-15
    Rm = rotation_rpy(20.0, -35.0, 50.0)
    # a point 3 mm off the plane and 4 mm outside the circle: 5 mm away
    q = c + Rm @ np.array([R + 0.004, 0.0, 0.003])
    assert p.deviation(q[None])[0] == pytest.approx(0.005, abs=1e-15)
    assert p.deviation(c[None])[0] == pytest.approx(R)   # the centre: R from every point


def test_the_tilted_circle_lies_in_its_tilted_plane():
    tilt = 30.0
    p = make_path('tilted_circle', R, SP, task_space='spatial', tilt=tilt)
    normal = rotation_rpy(tilt, 0.0, 0.0)[:, 2]
    assert np.max(np.abs(p.points @ normal)) < 1e-15
    np.testing.assert_allclose(np.linalg.norm(p.points, axis=1), R, rtol=1e-14)
    assert np.ptp(p.points[:, 2]) == pytest.approx(2 * R * np.sin(np.deg2rad(tilt)), rel=1e-4)
    assert np.max(p.deviation(p.points)) < 1e-15


def test_the_helix_rises_its_pitch_per_turn_at_the_reference_spacing():
    pitch = 0.02
    p = make_path('helix', 0.04, SP, laps=2.0, task_space='spatial', pitch=pitch)
    step = np.linalg.norm(np.diff(p.points, axis=0), axis=1)
    np.testing.assert_allclose(step, SP, rtol=1e-4)            # along the 3-D curve
    assert p.points[-1, 2] == pytest.approx(2 * pitch, abs=2 * SP)
    np.testing.assert_allclose(np.hypot(p.points[:, 0], p.points[:, 1]), 0.04, rtol=1e-14)
    assert np.max(p.deviation(p.points)) < 1e-6                # on its dense polyline
    # the polyline is open: the end does not join the start
    assert np.linalg.norm(p.polyline[-1] - p.polyline[0]) == pytest.approx(2 * pitch)
    # 2 mm radially outward from a reference point: 2 mm from the curve
    q = p.points[100].copy()
    q[:2] *= (0.04 + 0.002) / 0.04
    assert p.deviation(q[None])[0] == pytest.approx(0.002, abs=1e-6)


def test_the_figure_eight_starts_at_its_crossing_and_closes():
    p = make_path('figure_eight', R, SP)
    np.testing.assert_allclose(p.points[0], 0.0, atol=1e-18)
    np.testing.assert_array_equal(p.polyline[0], p.polyline[-1])
    assert np.ptp(p.points[:, 0]) == pytest.approx(2 * R, rel=1e-3)
    assert np.ptp(p.points[:, 1]) == pytest.approx(R, rel=1e-3)
    assert np.max(p.deviation(p.points)) < 1e-6


def test_polygon_edge_deviation_in_3d():
    p = make_path('square', R, SP, task_space='spatial', center=[0.0, 0.0, -0.02])
    mid = 0.5 * (p.vertices[0] + p.vertices[1])                # top edge, y = +R/2
    assert p.deviation((mid + [0.0, 0.003, 0.0])[None])[0] == pytest.approx(0.003)
    assert p.deviation((mid + [0.0, 0.0, 0.004])[None])[0] == pytest.approx(0.004)
    assert p.vertex_distance(p.vertices).max() == 0.0


def test_a_planar_center_moves_the_path_in_the_bending_plane():
    c = np.array([0.01, -0.02])
    base, moved = make_path('pentagon', R, SP), make_path('pentagon', R, SP, center=c)
    np.testing.assert_array_equal(moved.points, base.points + c)
    assert np.max(moved.deviation(moved.points)) < 1e-15
    circle = make_path('circle', R, SP, center=c)
    assert np.max(circle.deviation(circle.points)) < 1e-15


@pytest.mark.parametrize('kw, part', [
    ({'shape': 'helix'}, 'needs task_space = spatial'),
    ({'shape': 'circle', 'rotation': (10.0, 0.0, 0.0)}, 'rotation must be 0'),
    ({'shape': 'helix', 'task_space': 'spatial', 'pitch': 0.0}, 'nonzero pitch'),
    ({'shape': 'circle', 'task_space': 'spatial', 'center': [0.0, 0.0]}, 'must be 3 finite'),
    ({'shape': 'circle', 'center': [np.nan, 0.0]}, 'must be 2 finite'),
])
def test_a_path_that_cannot_be_built_says_why(kw, part):
    shape = kw.pop('shape')
    with pytest.raises(PathError, match=part):
        make_path(shape, R, SP, **kw)


def test_path_for_reads_the_placement_parameters():
    n = 4
    cfg = validate({'task_space': 'spatial', 'tendon_angles': [0.0, 90.0, 180.0, 270.0],
                    'tau0': [1.65] * (n + 1), 'plant_stiffness': [90.0] * (n + 1),
                    'stiffness': [90.0] * (n + 1), 'dy_max': [1e-3] * (n + 1),
                    'dy_min': [-1e-3] * (n + 1), 'travel_min': [-0.02] * (n + 1),
                    'travel_max': [0.02] * (n + 1), 'probe_delta': [2e-5] * (n + 1),
                    'probe_delta_max': [2e-3] * (n + 1), 'actuator_step_max': [2e-3] * (n + 1),
                    'path': 'helix', 'path_size': 0.04, 'helix_pitch': -0.01,
                    'path_center': [0.0, 0.01, -0.02], 'path_rotation': [0.0, 0.0, 45.0]})
    p = path_for(cfg)
    assert p.shape == 'helix' and p.dim == 3
    np.testing.assert_allclose(p.points[0], [0.04 * np.sqrt(0.5), 0.01 + 0.04 * np.sqrt(0.5),
                                             -0.02], atol=1e-15)
    assert p.points[-1, 2] < -0.02                              # descends
    assert cfg['wall_point'] == (0.06, 0.0, 0.0)                # the planar default, lifted
