"""The labelled grasp attempts of one local LeRobot dataset: load it, find its closures, attach labels.

    found = find_attempts(DatasetSource(root=root), TriggerConfig(preset="piper"), LabelConfig("weak"))
    found.attempts, found.skipped, found.labelled()

The one place every command (contactguard-attempts, -fit, -eval) turns a dataset root into attempts.
"""

import logging
from collections.abc import Sequence
from dataclasses import dataclass

from lerobot.datasets.lerobot_dataset import LeRobotDataset

from lerobot_contactguard.attempts.extract import (
    DatasetSource,
    GraspAttempt,
    SkippedClosure,
    extract_attempts,
)
from lerobot_contactguard.attempts.labels import LabelConfig, label_attempts
from lerobot_contactguard.robots.presets import check_action_names
from lerobot_contactguard.robots.trigger import GripperTrigger, TriggerConfig

logger = logging.getLogger(__name__)


@dataclass
class FoundAttempts:
    """The grasp attempts of one dataset.

    Attributes:
        dataset: the dataset, read from its local root.
        trigger: the trigger the closures were found with (resolved against the dataset's action names).
        labels: the label source that labelled them.
        attempts: every attempt, in episode order; ``label`` is None where the source has none.
        skipped: the closures that are not attempts, each with its reason.
    """

    dataset: LeRobotDataset
    trigger: GripperTrigger
    labels: LabelConfig
    attempts: list[GraspAttempt]
    skipped: list[SkippedClosure]

    def labelled(self) -> list[GraspAttempt]:
        """The attempts with a label; raises if there are none."""
        labelled = [a for a in self.attempts if a.label is not None]
        if not labelled:
            raise ValueError(
                f"None of the {len(self.attempts)} grasp attempts in {self.dataset.root} has a label from "
                f"source {self.labels.source!r}."
            )
        return labelled


def find_attempts(
    source: DatasetSource,
    trigger: GripperTrigger | TriggerConfig,
    labels: LabelConfig,
    k_pre: int = 15,
    n_context: int = 3,
    horizon: int = 30,
    action_names: Sequence[str] | None = None,
) -> FoundAttempts:
    """Loads ``source`` (``DatasetSource.load``: its files checked first), finds its grasp attempts with the
    trigger (a ``TriggerConfig`` is built against the dataset's action names) and labels them.

    Args:
        source: the local dataset (root, episodes).
        trigger: the trigger, or the ``--trigger.*`` options to build it from.
        labels: the label source.
        k_pre: frames between the anchor t and the closure T_g. Default 15.
        n_context: C, history frames up to the anchor. Default 3.
        horizon: K, actions from the anchor. Default 30.
        action_names: the action names, in order, the attempts will be read with (a world model's); the
            dataset must have exactly these. None: any. Default None.

    Raises:
        ValueError: other action names than ``action_names``, or no attempt at all.
    """
    dataset = source.load()
    if action_names is not None:
        check_dataset_actions(dataset, action_names)
    if isinstance(trigger, TriggerConfig):
        trigger = trigger.build(dataset.meta.names.get("action"))
    attempts, skipped = extract_attempts(dataset, trigger, k_pre, n_context, horizon)
    for miss in skipped:
        logger.debug("%s: closure skipped: %s", dataset.root, miss)
    if not attempts:
        raise ValueError(
            f"No grasp attempts found in {dataset.root} with trigger {trigger.to_dict()} (k_pre={k_pre}, "
            f"C={n_context}, K={horizon}); {len(skipped)} closures skipped (too close to an episode edge or "
            "never opened)."
        )
    found = FoundAttempts(
        dataset, trigger, labels, label_attempts(attempts, dataset, labels, trigger), skipped
    )
    logger.info(
        "%s: %d attempts (%d labelled), %d closures skipped",
        dataset.root,
        len(attempts),
        sum(a.label is not None for a in found.attempts),
        len(skipped),
    )
    return found


def check_dataset_actions(dataset: LeRobotDataset, expected: Sequence[str]) -> None:
    """Raises unless the dataset's action names are ``expected`` (a world model's), in order
    (``robots.presets.check_action_names``)."""
    names = dataset.meta.names.get("action") or []
    check_action_names(names, expected, f"the dataset {dataset.root}", "the world model")
