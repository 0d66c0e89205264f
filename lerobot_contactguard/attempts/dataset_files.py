"""Check a local LeRobot dataset's files before lerobot reads it, so that what is wrong has a name.

lerobot's loader meets a missing video file by deciding the local copy is incomplete and asking the Hub
(offline: ``OfflineModeIsEnabled``), a truncated parquet file with a pyarrow error that names no file, and an
episode index that is not in the dataset with an IndexError. These checks read only ``meta/info.json``, the
parquet footers and the episode table, and raise ValueError / FileNotFoundError naming the file and what was
expected.
"""

import json
from pathlib import Path

import pyarrow.parquet as pq


def missing_datasets(roots) -> list[str]:
    """The ``roots`` that hold no LeRobot dataset (no ``meta/info.json``), in order; checked before lerobot
    opens a root, which would create the folder at a path that is not there."""
    return [str(r) for r in roots if not (Path(r) / "meta" / "info.json").is_file()]


def check_local_dataset(root: Path, episodes: list[int] | None = None) -> None:
    """Raises if the dataset at ``root`` cannot be read as it stands: a broken info.json, an unreadable
    parquet file, ``episodes`` it does not have, or a missing video file of those episodes."""
    root = Path(root)
    info_path = root / "meta" / "info.json"
    if not info_path.is_file():
        raise FileNotFoundError(f"No LeRobot dataset at root={root} (expected meta/info.json).")
    try:
        info = json.loads(info_path.read_text())
        int(info["total_episodes"])  # check_episodes counts the episodes by it
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
        raise ValueError(f"{info_path} is not a LeRobot info.json ({type(err).__name__}: {err}).") from err
    for path in sorted((root / "meta").rglob("*.parquet")) + sorted((root / "data").rglob("*.parquet")):
        try:
            pq.read_metadata(path)
        except Exception as err:  # pyarrow raises ArrowInvalid / OSError, naming no file
            raise ValueError(
                f"{path} is not a readable parquet file ({err}): the dataset at {root} is damaged or was "
                "copied incompletely."
            ) from err
    if episodes is not None:
        check_episodes(root, episodes, "--dataset.episodes")
    video_keys = [k for k, f in info.get("features", {}).items() if f.get("dtype") == "video"]
    if video_keys:
        _check_videos(root, info, video_keys, episodes)


def _check_videos(root: Path, info: dict, video_keys: list[str], episodes: list[int] | None) -> None:
    """Every video file the episodes point to exists (the episode table names chunk and file per key)."""
    tables = sorted((root / "meta" / "episodes").rglob("*.parquet"))
    columns = [c for k in video_keys for c in (f"videos/{k}/chunk_index", f"videos/{k}/file_index")]
    missing = []
    for table_path in tables:
        table = pq.read_table(table_path, columns=["episode_index", *columns]).to_pydict()
        for row, episode in enumerate(table["episode_index"]):
            if episodes is not None and episode not in episodes:
                continue
            for key in video_keys:
                name = info["video_path"].format(
                    video_key=key,
                    chunk_index=table[f"videos/{key}/chunk_index"][row],
                    file_index=table[f"videos/{key}/file_index"][row],
                )
                if not (root / name).is_file() and name not in missing:
                    missing.append(name)
    if missing:
        raise FileNotFoundError(
            f"The dataset at {root} lacks {len(missing)} video file(s) of {video_keys}, e.g. {root / missing[0]}: "
            "it was copied without (all of) its videos/ folder. Copy the videos, or use a dataset with them."
        )


def dataset_episodes(root: Path, episodes: list[int] | None) -> set[int]:
    """The episode indices a split reads from the dataset at ``root``: ``episodes``, or (None) all that its
    ``meta/info.json`` counts; empty where there is no info.json (opening the split then names that)."""
    if episodes is not None:
        return set(episodes)
    info = Path(root) / "meta" / "info.json"
    return set(range(int(json.loads(info.read_text())["total_episodes"]))) if info.is_file() else set()


def shared_episodes(a: tuple[Path, list[int] | None], b: tuple[Path, list[int] | None]) -> list[int]:
    """The episodes two splits, each (root, episodes or None for all), both read: none unless their roots
    are one folder (``Path.resolve``: a copy of a dataset elsewhere is another dataset here)."""
    if Path(a[0]).resolve() != Path(b[0]).resolve():
        return []
    return sorted(dataset_episodes(*a) & dataset_episodes(*b))


EpisodeSelection = list[int] | list[list[int] | None] | None
"""A command's episode flag: None (every episode of each root), one list of indices (of its one root), or one
entry per root, a list of indices or None (every episode of that root)."""


def episodes_per_root(
    n_roots: int, episodes: EpisodeSelection, flag: str, roots_flag: str
) -> list[list[int] | None]:
    """Each of ``n_roots`` roots' episodes (None: all of it) that ``episodes`` (``flag``) select; raises where
    its form does not fit the roots ``roots_flag`` names. Reads nothing from disk (``check_episode_selection``
    also checks the indices)."""
    if episodes is None:
        return [None] * n_roots
    if all(isinstance(e, int) for e in episodes):
        if n_roots != 1:
            raise ValueError(
                f"{flag}={name_episodes(list(episodes))} selects episodes of one dataset, but {roots_flag} names "
                f"{n_roots} roots; give one list per root (null: all of that root), e.g. {flag}='[[0,1,2],null]'."
            )
        return [list(episodes)]
    if not all(e is None or isinstance(e, list) for e in episodes):
        raise ValueError(
            f"{flag}={episodes}: give either episode indices of one dataset or one list per {roots_flag} root "
            "(null: all of that root), not both."
        )
    if len(episodes) != n_roots:
        raise ValueError(
            f"{flag} gives {len(episodes)} episode list(s) for the {n_roots} roots of {roots_flag}; give one per "
            "root, in its order (null: all of that root)."
        )
    return [None if e is None else list(e) for e in episodes]


def check_episode_selection(
    roots: list[Path], episodes: EpisodeSelection, flag: str, roots_flag: str
) -> list[list[int] | None]:
    """Each root's episodes (``episodes_per_root``), raising unless each list names episodes its root has
    (``check_episodes``; the flag named as ``flag[i]`` for the i-th root's list)."""
    selection = episodes_per_root(len(roots), episodes, flag, roots_flag)
    nested = episodes is not None and not all(isinstance(e, int) for e in episodes)
    for i, (root, chosen) in enumerate(zip(roots, selection, strict=True)):
        if chosen is not None:
            check_episodes(root, chosen, f"{flag}[{i}]" if nested else flag)
    return selection


def check_episodes(root: Path, episodes: list[int], flag: str) -> None:
    """Raise unless ``episodes`` (given by ``flag``) are episodes of the dataset at ``root``, naming the others."""
    available = dataset_episodes(root, None)
    wrong = sorted(set(episodes) - available)
    if wrong or not episodes:
        raise ValueError(
            f"{flag}={name_episodes(sorted(set(episodes)))}: the dataset at {root} has episodes "
            f"0..{len(available) - 1}{f', not {name_episodes(wrong)}' if wrong else ''}."
        )


def name_episodes(episodes: list[int], limit: int = 8) -> str:
    """``[0, 1, 2]``, or the first ``limit`` and how many more: episode lists in error messages."""
    shown = ", ".join(str(e) for e in episodes[:limit])
    return f"[{shown}]" if len(episodes) <= limit else f"[{shown}, ... ({len(episodes)} in all)]"
