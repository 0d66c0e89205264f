"""The guard's model card: ``templates/guard_card.md`` filled from a guard's ``guard.json`` record.

The template ships inside the package (so an installed, non-editable package finds it);
``model_cards/guard_card.md`` at the repository root is the same file, for readers of the repository.
"""

from collections.abc import Mapping
from importlib.resources import files
from typing import Any

from huggingface_hub import ModelCard, ModelCardData

TEMPLATE_NAME = "guard_card.md"
BASE_TAGS = ("robotics", "lerobot", "contactguard", "failure-detection")


def template_text() -> str:
    """The Jinja2 template of the guard card, as shipped in the package."""
    return files("lerobot_contactguard").joinpath("templates", TEMPLATE_NAME).read_text(encoding="utf-8")


def card_data(info: Mapping[str, Any]) -> ModelCardData:
    """The card's YAML front matter (licence, library, tags, dataset) from a guard.json record."""
    meta = info["metadata"]
    tags = list(dict.fromkeys([*BASE_TAGS, *meta["tags"]]))  # ordered, without duplicates
    dataset = meta["dataset_repo_id"]
    return ModelCardData(
        license=meta["license"],
        library_name="lerobot",
        pipeline_tag="robotics",
        tags=tags,
        datasets=[dataset] if dataset else None,
    )


def render_guard_card(info: Mapping[str, Any], repo_id: str | None = None) -> ModelCard:
    """Fills the guard card from a guard.json record (``ContactGuard.to_info()``).

    Args:
        info: the guard.json record: tau, k_pre, horizon, fps, trigger, camera_keys, action_names, ...,
            and ``metadata`` (task, robot_type, dataset_repo_id, training, offline_metrics, closed_loop).
        repo_id: the Hub repository the card is pushed to, shown in the usage snippet; None: a placeholder.
    """
    meta = info["metadata"]
    trigger = info["trigger"]
    grippers = trigger.get("gripper_names") or [f"action[{i}]" for i in trigger["gripper_indices"]]
    context = {**info, **meta, "trigger_grippers": grippers, "repo_id": repo_id}
    context.pop("metadata")
    return ModelCard.from_template(card_data(info), template_str=template_text(), **context)
