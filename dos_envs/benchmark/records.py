"""The on-disk layout of a benchmark run: one JSON record per episode, written atomically, and the rules that
decide which recorded episodes a rerun may keep.

    <out>/episodes/<scenario>/case<k>_rep<r>.json   one record per episode (metrics, or the error traceback;
                                                    seed<s>_rep0.json for the procedural variant of seed s;
                                                    case<k>_twin_rep<r>.json for the case's hazard-free twin)
    <out>/videos/<scenario>_case<k>_rep<r>.gif      top-down videos of the episodes asked for
    <out>/summary.csv, <out>/summary.json           the table (written by `summary.py`)
    <out>/runs.jsonl                                one line per invocation: host, commit, wall time, load
                                                    (`dos_envs.plumbing.provenance`)
    <out>/.lock                                     held by the run using the folder (`RecordStore.exclusive`)
"""
from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.util
import json
import os
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dos_envs.plumbing.process import FolderError, exclusive_folder

if TYPE_CHECKING:
    from .agents import AgentRecipe


CODE_PACKAGES = ("dos_envs", "experts", "reasonnet_agent", "rl_agent")


class RunError(RuntimeError):
    """A run that must not start, e.g. because its output folder belongs to another agent."""


@dataclass(frozen=True)
class Episode:
    """One episode to run: a fixed case of a scenario, in one repeat, or (`case` None) its procedural variant
    of `seed`; the scene itself, or (`twin`) its counterfactual twin without the hazard."""

    scenario: str
    env_id: str
    case: int | None
    repeat: int
    seed: int
    video: bool = False
    twin: bool = False

    @property
    def stem(self) -> str:
        """The episode's file stem, e.g. case5_rep0, case5_twin_rep0, or seed5003_rep0 for a procedural variant."""
        which = f"seed{self.seed}" if self.case is None else f"case{self.case}"
        return f"{which}{'_twin' if self.twin else ''}_rep{self.repeat}"

    @property
    def name(self) -> str:
        return f"{self.scenario}/{self.stem}"


@functools.lru_cache(maxsize=1)
def code_version() -> str:
    """A digest of the Python source of the packages a run executes (the envs, the experts, the agents): a
    record made by other code (a changed scenario, rule or agent) is not this run's result."""
    digest = hashlib.sha1()
    for package in CODE_PACKAGES:
        spec = importlib.util.find_spec(package)
        if spec is None or spec.origin is None:
            continue
        root = Path(spec.origin).parent
        for path in sorted(root.rglob("*.py")):
            digest.update(str(path.relative_to(root.parent)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


@dataclass(frozen=True)
class AgentIdentity:
    """What makes episodes recorded earlier comparable with this run's: the same agent, built the same way
    from the same files (`artifacts`: the SHA-256 of each file it loads, so a checkpoint retrained at the same
    path is another agent), driving the same env config, with the same code. Values are stored as they read
    back from JSON, so they compare equal."""

    agent: str
    agent_kwargs: dict[str, Any]
    artifacts: dict[str, str]
    env_config: dict[str, Any]
    privileged: bool
    code: str

    @classmethod
    def of(cls, agent: str, agent_kwargs: dict[str, Any], recipe: AgentRecipe):
        """The identity of `agent` called with `agent_kwargs`, whose resolved `recipe` names its files, env
        config and privilege."""
        return cls(agent, _json_roundtrip(agent_kwargs), dict(recipe.artifacts), _json_roundtrip(recipe.env_config),
                   bool(recipe.cls.privileged), code_version())

    def matches(self, record: dict[str, Any]) -> bool:
        return all(record.get(key) == value for key, value in asdict(self).items())


def _json_roundtrip(value: Any) -> Any:
    return json.loads(json.dumps(value))


def episode_record(
    identity: AgentIdentity,
    episode: Episode,
    *,
    metrics: dict[str, Any] | None,
    steps: int,
    wall_time_s: float,
    error: str | None,
) -> dict[str, Any]:
    """The JSON record of one episode: `metrics` when it finished, else the `error` traceback."""
    return {
        **asdict(identity),
        "scenario": episode.scenario,
        "env_id": episode.env_id,
        "case": episode.case,
        "repeat": episode.repeat,
        "seed": episode.seed,
        "twin": episode.twin,
        "metrics": metrics,
        "steps": steps,
        "wall_time_s": wall_time_s,
        "error": error,
    }


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside `path` to write to; it replaces `path` only if the block succeeds, so a
    killed writer never leaves a half-written file under the final name."""
    path.parent.mkdir(parents=True, exist_ok=True)
    # Named by process (each file has one writer at a time); unlike mkstemp's 0600, it gets the umask's mode.
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_json(path: Path, data: Any) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2) + "\n")


class RecordStore:
    """The episode records and videos under one output folder."""

    def __init__(self, out_dir: Path) -> None:
        self.out_dir = Path(out_dir)
        self.episodes_dir = self.out_dir / "episodes"
        self.videos_dir = self.out_dir / "videos"

    def record_path(self, episode: Episode) -> Path:
        return self.episodes_dir / f"{episode.name}.json"

    def video_path(self, episode: Episode) -> Path:
        return self.videos_dir / f"{episode.scenario}_{episode.stem}.gif"

    def write(self, record: dict[str, Any], episode: Episode) -> None:
        write_json(self.record_path(episode), record)

    def read(self, episode: Episode) -> dict[str, Any] | None:
        """The episode's record, or None when there is none (or it is not a JSON object, so it runs again)."""
        return _read_record(self.record_path(episode))

    @contextlib.contextmanager
    def exclusive(self) -> Iterator[None]:
        """Check that the output folder can be written, then hold its lock (`exclusive_folder`) for the block.

        Raises RunError, before any episode runs, when the folder is a file, cannot be created or written
        (read-only, no permission), or another live run holds it: two runs writing one folder would mix
        their records (the owner check alone runs only at start-up). A dead run's lock does not block."""
        try:
            with exclusive_folder(self.out_dir):
                self.episodes_dir.mkdir(exist_ok=True)
                yield
        except FolderError as err:
            raise RunError(f"{err}; choose another --out") from None

    def check_owner(self, identity: AgentIdentity) -> None:
        """Refuse an output folder holding records of another agent: mixing them would corrupt the table."""
        for path in sorted(self.episodes_dir.glob("*/*.json")):
            record = _read_record(path)
            agent = None if record is None else record.get("agent")
            if record is not None and agent != identity.agent:
                raise RunError(
                    f"{self.out_dir} holds episodes of agent {agent!r} (e.g. {path}), not {identity.agent!r}; "
                    f"choose another --out"
                )

    def is_done(self, episode: Episode, identity: AgentIdentity) -> bool:
        """Whether a rerun may keep the episode's record: it finished without error, with this agent, config
        and code, and its video exists if one is asked for. Error records are always run again."""
        record = self.read(episode)
        return (
            record is not None
            and record.get("error") is None
            and identity.matches(record)
            and (not episode.video or self.video_path(episode).is_file())
        )


def _read_record(path: Path) -> dict[str, Any] | None:
    """A record file's JSON object; None when missing, unparsable or not an object (e.g. a list)."""
    try:
        record = json.loads(path.read_text())
    except (FileNotFoundError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return record if isinstance(record, dict) else None
