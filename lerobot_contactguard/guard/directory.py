"""The guard directory, locally and on the Hub: what ``ContactGuard.save_pretrained`` writes and
``ContactGuard.from_pretrained`` reads and checks.

Layout::

    guard.json          format version, tau, k_pre, horizon, fps, trigger, cameras, actions, fingerprint, ...
    probe.safetensors   the probe's weights (+ probe.json, its config, tau and validation metrics)
    world_model/        the contactguard_wm checkpoint: config.json, model.safetensors and its processors
    README.md           the model card (lerobot_contactguard/templates/guard_card.md, filled)

Every damaged or inconsistent part is named in one error (the file and what is wrong) instead of a library
traceback.
"""

import json
import math
import tempfile
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import lerobot
from draccus.utils import ParsingError
from huggingface_hub import HfApi, snapshot_download
from huggingface_hub.errors import HFValidationError, LocalEntryNotFoundError
from safetensors import SafetensorError

from ..probe import PROBE_META, PROBE_WEIGHTS, FailureProbe
from ..version import __version__
from ..world_model import ContactGuardWMPolicy, load_world_model, save_world_model
from .model_card import render_guard_card
from .parts import world_model_action_names

if TYPE_CHECKING:
    from .contact_guard import ContactGuard

GUARD_FORMAT_VERSION = 1
GUARD_JSON = "guard.json"
WORLD_MODEL_DIR = "world_model"
MODEL_CARD = "README.md"
REQUIRED_FILES = (
    GUARD_JSON,
    PROBE_WEIGHTS,
    PROBE_META,
    f"{WORLD_MODEL_DIR}/config.json",
    f"{WORLD_MODEL_DIR}/model.safetensors",
)
GUARD_JSON_KEYS = (
    "format_version", "fps", "k_pre", "horizon", "fail_safe_verdict", "latency_budget_ms", "tau", "trigger",
    "camera_keys", "action_names", "world_model_fingerprint", "metadata",
)  # fmt: skip
"""The guard.json entries ``from_pretrained`` reads (``action_range`` and ``frame_shapes`` are optional)."""


@dataclass
class GuardMetadata:
    """Provenance and results of a guard, saved in guard.json and shown on its model card. All optional.

    Attributes:
        task: what the robot does, in words (e.g. ``"pick up the cup"``). Default None.
        robot_type: the lerobot robot type it was built for (e.g. ``"piper_follower"``). Default None.
        dataset_repo_id: the LeRobot dataset of the world model and the attempts. Default None.
        world_model_training: how the world model was trained (e.g. ``{"steps": 20000, "batch_size": 64}``).
        probe_training: how the probe was fitted (e.g. ``{"attempts": 120, "failures": 40}``).
        offline_metrics: metrics on held-out attempts, name -> number (e.g. ``{"test_auc": 0.97}``).
        closed_loop: closed-loop results, name -> number (e.g. ``{"success_rate_guarded": 0.9}``).
        license: licence of the weights, for the card. Default ``"apache-2.0"``.
        tags: extra Hub tags. Default [].
    """

    task: str | None = None
    robot_type: str | None = None
    dataset_repo_id: str | None = None
    world_model_training: dict[str, Any] = field(default_factory=dict)
    probe_training: dict[str, Any] = field(default_factory=dict)
    offline_metrics: dict[str, float] = field(default_factory=dict)
    closed_loop: dict[str, float] = field(default_factory=dict)
    license: str = "apache-2.0"
    tags: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        for name in ("offline_metrics", "closed_loop"):
            for key, value in getattr(self, name).items():
                if not (isinstance(value, int | float) and math.isfinite(value)):
                    raise ValueError(f"`{name}[{key!r}]` must be a finite number, got {value!r}.")
        if not all(isinstance(tag, str) for tag in self.tags):
            raise ValueError(f"`tags` must be strings, got {self.tags!r}.")
        if not self.license:
            raise ValueError("`license` must name a licence, got an empty value.")
        for name in ("world_model_training", "probe_training"):
            try:
                json.dumps(getattr(self, name))
            except TypeError as err:
                raise ValueError(f"`{name}` must be JSON-serialisable: {err}") from err

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "GuardMetadata":
        """Inverse of ``asdict``; names unknown keys."""
        unknown = sorted(set(data) - set(cls.__dataclass_fields__))
        if unknown:
            raise ValueError(
                f"Unknown guard metadata keys {unknown}; known: {sorted(cls.__dataclass_fields__)}."
            )
        return cls(**data)


@dataclass(frozen=True)
class SavedGuard:
    """A guard directory, read and checked by :func:`load_guard_directory`.

    Attributes:
        root: the local directory (the Hub snapshot for a repo id).
        info: its guard.json record.
        world_model: the contactguard_wm, strictly loaded, its fingerprint the one guard.json records.
        probe: the FailureProbe bound to that world model, its tau the one guard.json records.
    """

    root: Path
    info: dict[str, Any]
    world_model: ContactGuardWMPolicy
    probe: FailureProbe


# ----- writing ------------------------------------------------------------------------------------------------
def guard_info(guard: "ContactGuard") -> dict[str, Any]:
    """The guard.json record of ``guard``."""
    return {
        "format_version": GUARD_FORMAT_VERSION,
        "package_version": __version__,
        "lerobot_version": lerobot.__version__,
        **asdict(guard.config),
        "tau": guard.tau,
        "trigger": guard.trigger.to_dict(),
        "camera_keys": guard.camera_keys,
        "action_names": guard.action_names,
        "world_model": _world_model_summary(guard.world_model),
        "world_model_fingerprint": guard.fingerprint,
        "action_range": guard.action_range,
        "frame_shapes": guard.frame_shapes or None,
        "probe_metrics": guard.probe.val_metrics,
        "metadata": asdict(guard.metadata),
    }


def save_guard(guard: "ContactGuard", save_directory: str | Path, repo_id: str | None = None) -> Path:
    """Writes the guard directory (see the module docstring); ``repo_id`` goes into the card's usage.

    ``save_directory`` must be new, empty or a guard directory (which is updated in place): the files of
    another folder (a README.md of yours) are never overwritten."""
    root = Path(save_directory)
    if root.is_dir() and any(root.iterdir()) and not (root / GUARD_JSON).is_file():
        raise FileExistsError(
            f"{root} is not empty and is not a guard directory; saving would overwrite its files "
            f"({', '.join(relative_files(root)[:3])}, ...): choose a new or empty directory."
        )
    root.mkdir(parents=True, exist_ok=True)
    info = guard_info(guard)
    save_world_model(guard.world_model, root / WORLD_MODEL_DIR)
    guard.probe.save(root)
    (root / GUARD_JSON).write_text(json.dumps(info, indent=2) + "\n")
    render_guard_card(info, repo_id).save(root / MODEL_CARD)
    return root


def push_guard(
    guard: "ContactGuard",
    repo_id: str,
    *,
    private: bool | None = None,
    commit_message: str = "Upload ContactGuard",
    revision: str | None = None,
    token: str | None = None,
) -> Any:
    """Creates the model repo if needed and uploads a fresh guard directory; returns the commit."""
    api = HfApi(token=token)
    api.create_repo(repo_id, private=private, repo_type="model", exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        save_guard(guard, tmp, repo_id=repo_id)
        return api.upload_folder(
            repo_id=repo_id, folder_path=tmp, commit_message=commit_message, revision=revision
        )


def relative_files(root: Path) -> list[str]:
    """The sorted relative paths of every file under ``root``."""
    return sorted(path.relative_to(root).as_posix() for path in root.rglob("*") if path.is_file())


# ----- reading ------------------------------------------------------------------------------------------------
def load_guard_directory(
    repo_id_or_dir: str | Path,
    revision: str | None = None,
    device: str = "cpu",
    *,
    cache_dir: str | Path | None = None,
    token: str | None = None,
) -> SavedGuard:
    """Reads a guard directory or Hub repo (offline: the local Hub cache) and checks its parts together.

    Checks the format version, the required files, the world model's fingerprint against guard.json and
    the probe, and the cameras, actions and tau that guard.json records.
    """
    root = resolve_guard_dir(repo_id_or_dir, revision=revision, cache_dir=cache_dir, token=token)
    info = read_guard_info(root)
    world_model = load_checked_world_model(root / WORLD_MODEL_DIR, device=device)
    fingerprint = world_model.fingerprint()
    if fingerprint != info["world_model_fingerprint"]:
        raise ValueError(
            f"{root / WORLD_MODEL_DIR} has fingerprint {fingerprint[:16]}..., but {root / GUARD_JSON} "
            f"records {info['world_model_fingerprint'][:16]}...: the world model was replaced or altered."
        )
    _check_recorded(info, world_model, root)
    probe = _load_probe(root, fingerprint)
    if not math.isclose(probe.tau, info["tau"], rel_tol=0, abs_tol=1e-12):
        raise ValueError(
            f"{root / PROBE_META} has tau={probe.tau}, {root / GUARD_JSON} has tau={info['tau']}."
        )
    return SavedGuard(root, info, world_model, probe)


def resolve_guard_dir(
    repo_id_or_dir: str | Path,
    revision: str | None = None,
    cache_dir: str | Path | None = None,
    token: str | None = None,
) -> Path:
    """A local guard directory as is, else the Hub snapshot (the local cache when ``HF_HUB_OFFLINE=1``)."""
    path = Path(repo_id_or_dir)
    if path.is_dir():
        return path
    try:
        return Path(
            snapshot_download(str(repo_id_or_dir), revision=revision, cache_dir=cache_dir, token=token)
        )
    except (HFValidationError, LocalEntryNotFoundError) as err:
        raise FileNotFoundError(
            f"{str(repo_id_or_dir)!r} is neither a local guard directory nor a Hub repo that could be "
            f"downloaded or found in the local Hub cache (revision {revision or 'main'}): {err}"
        ) from err


def read_guard_info(root: Path) -> dict[str, Any]:
    """guard.json of a guard directory, after checking its format version and the required files."""
    path = root / GUARD_JSON
    if not path.is_file():
        raise FileNotFoundError(f"{root} has no {GUARD_JSON}: not a ContactGuard directory.")
    try:
        info = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{path} is not valid JSON ({err}): the guard directory is damaged.") from err
    if not isinstance(info, dict):
        raise ValueError(f"{path} must hold a JSON object, got {type(info).__name__}.")
    version = info.get("format_version")
    if not isinstance(version, int) or version > GUARD_FORMAT_VERSION:
        raise ValueError(
            f"{root / GUARD_JSON} has format_version {version!r} (written by lerobot_contactguard "
            f"{info.get('package_version', '?')}); this lerobot_contactguard {__version__} reads format "
            f"versions up to {GUARD_FORMAT_VERSION}: upgrade the package."
        )
    missing = [name for name in REQUIRED_FILES if not (root / name).is_file()]
    if missing:
        raise FileNotFoundError(f"Guard directory {root} lacks {missing}.")
    absent = [key for key in GUARD_JSON_KEYS if key not in info]
    if absent:
        raise ValueError(
            f"{path} lacks {absent} (contactguard-fit writes them): the guard.json is incomplete."
        )
    return info


def load_checked_world_model(path: str | Path, device: str = "cpu") -> ContactGuardWMPolicy:
    """``load_world_model``, with a damaged checkpoint (truncated weights, a broken config.json, a config
    that no longer matches the weights) named in one ValueError instead of a library traceback."""
    path = Path(path)
    try:
        return load_world_model(path, device=device)
    except SafetensorError as err:
        raise ValueError(
            f"{path / 'model.safetensors'} cannot be read ({err}): truncated or damaged."
        ) from err
    except (json.JSONDecodeError, ParsingError) as err:
        raise ValueError(f"{path / 'config.json'} is not a valid world-model config: {err}") from err
    except RuntimeError as err:
        if "state_dict" not in str(err):
            raise
        first = next((line.strip() for line in str(err).splitlines()[1:] if line.strip()), str(err))
        raise ValueError(
            f"{path / 'config.json'} does not match the weights in {path / 'model.safetensors'} ({first}): "
            "the config was edited or belongs to another checkpoint."
        ) from err


def _load_probe(root: Path, fingerprint: str) -> FailureProbe:
    """``FailureProbe.load`` naming a damaged probe.safetensors / probe.json."""
    try:
        return FailureProbe.load(root, expected_fingerprint=fingerprint)
    except SafetensorError as err:
        raise ValueError(f"{root / PROBE_WEIGHTS} cannot be read ({err}): truncated or damaged.") from err
    except json.JSONDecodeError as err:
        raise ValueError(f"{root / PROBE_META} is not valid JSON ({err}).") from err
    except KeyError as err:
        raise ValueError(
            f"{root / PROBE_WEIGHTS} or {root / PROBE_META} lacks {err} (contactguard-fit writes it)."
        ) from err


def _check_recorded(info: Mapping[str, Any], world_model: ContactGuardWMPolicy, root: Path) -> None:
    """The cameras and actions in guard.json are the world model's."""
    recorded = {
        "camera_keys": list(world_model.camera_keys),
        "action_names": world_model_action_names(world_model),
    }
    for key, actual in recorded.items():
        if info[key] != actual:
            raise ValueError(f"{root / GUARD_JSON} records {key}={info[key]}, the world model has {actual}.")


def _world_model_summary(world_model: ContactGuardWMPolicy) -> dict[str, Any]:
    """The world model's main settings, for guard.json readers and the card (config.json is authoritative)."""
    config = world_model.config
    names = (
        "encoder_name",
        "image_size",
        "encoder_kwargs",
        "view_fusion",
        "n_context",
        "latent_dim",
        "depth",
        "use_state",
        "forecast_horizon",
        "forecast_landmarks",
        "forecast_plan_residual",
        "forecast_segments",
    )
    return {name: getattr(config, name) for name in names}
