"""Scene config validation, rendering of the three cameras, stepping."""

from __future__ import annotations

import numpy as np
import pytest

from lerobot_contactguard.sim.scene import AlohaScene, SceneConfig


def test_scene_config_rejects_bad_names_and_sizes():
    with pytest.raises(ValueError, match=r"Unknown task 'insertion_v9'; expected one of \['transfer_cube'\]"):
        SceneConfig(task="insertion_v9")
    with pytest.raises(ValueError, match=r"Unknown camera name\(s\) \['front'\]"):
        SceneConfig(cameras=("top", "front"))
    with pytest.raises(ValueError, match="action_repeat=3"):
        SceneConfig(action_repeat=3)
    with pytest.raises(ValueError, match="image_height=4"):
        SceneConfig(image_height=4)
    assert SceneConfig(action_repeat=5).fps == 10


@pytest.mark.slow
def test_three_cameras_render_and_step_moves_the_arm():
    scene = AlohaScene(SceneConfig(image_height=24, image_width=40))
    scene.reset(np.array([0.1, 0.5, 0.02]))
    images = scene.render()
    assert list(images) == ["top", "left_wrist", "right_wrist"]
    for image in images.values():
        assert image.shape == (24, 40, 3) and image.dtype == np.uint8 and image.std() > 0
    assert not np.array_equal(images["top"], images["right_wrist"])
    state = scene.state()
    target = state.copy()
    target[7] += 0.3  # right waist
    for _ in range(15):
        scene.step(target)
    assert scene.state()[7] - state[7] > 0.2
    assert scene.contacts().table and scene.contacts().n_fingers == 0
    with pytest.raises(ValueError, match="14-d action"):
        scene.step(np.zeros(7))


@pytest.mark.slow
def test_each_render_is_dm_controls_own_image_of_that_instant_and_stays_as_it_was():
    """The scene keeps one camera per view: its images are those of dm_control's ``physics.render`` (which
    builds a fresh camera each call), and a later render does not overwrite an image already returned."""
    scene = AlohaScene(SceneConfig(image_height=24, image_width=40))
    scene.reset(np.array([0.1, 0.5, 0.02]))
    target = scene.state()
    target[7] += 0.3  # right waist: the right wrist view moves
    before = scene.render()
    kept = {cam: image.copy() for cam, image in before.items()}
    for _ in range(5):
        scene.step(target)
    after = scene.render()
    for cam in scene.config.cameras:
        fresh = scene.physics.render(height=24, width=40, camera_id=cam)
        assert np.array_equal(after[cam], fresh), cam
        assert np.array_equal(before[cam], kept[cam]), cam
    assert not np.array_equal(before["right_wrist"], after["right_wrist"])
