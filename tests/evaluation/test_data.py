import numpy as np

from lerobot_contactguard.evaluation.data import concat_features


def test_concatenated_datasets_keep_their_episodes_apart(attempt_factory):
    a = attempt_factory(np.zeros((3, 3, 4)), np.zeros((3, 2, 2)), np.array([0, 1, 0]), np.array([0, 0, 2]))
    b = attempt_factory(np.ones((2, 3, 4)), np.ones((2, 2, 2)), np.array([1, 1]), np.array([0, 1]))
    a.metadata["dataset_root"], b.metadata["dataset_root"] = "ds_a", "ds_b"
    both = concat_features([a, b])
    assert len(both) == 5
    np.testing.assert_array_equal(both.episode_index, [0, 0, 2, 3, 4])
    np.testing.assert_array_equal(both.labels, [0, 1, 0, 1, 1])
    np.testing.assert_array_equal(both.context[3:], b.context)
    assert both.metadata["dataset_roots"] == ["ds_a", "ds_b"]
    assert concat_features([a]) is a
