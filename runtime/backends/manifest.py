"""Reading generated/manifest.json and checking it against the files beside it."""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from vsgen.errors import BackendError, ProvenanceError

GENERATED = Path(__file__).resolve().parent.parent.parent / "generated"


def generated_dir() -> Path:
    try:
        import vsgen.generated as g  # type: ignore[import-not-found, unused-ignore]  # (mypy does not follow the editable install's import hook)
        return Path(g.__file__).parent
    except ImportError:  # pragma: no cover
        return GENERATED


@dataclass(frozen=True)
class Layout:
    """The Θ index map: a name, a group and a point (1-based, None if common) per entry."""

    names: list[str]
    groups: list[str]
    point: list[int | None]
    theta1: list[list[int]]
    theta2: list[list[int]]

    @property
    def p(self) -> int:
        return len(self.names)


@dataclass(frozen=True)
class Manifest:
    root: Path
    data: dict[str, Any]

    @property
    def configurations(self) -> dict[str, Any]:
        configurations: dict[str, Any] = self.data["configurations"]
        return configurations

    def config(self, name: str) -> dict[str, Any]:
        spec: dict[str, Any] = self.configurations[name]
        return spec

    @property
    def n_joints(self) -> int:
        """The joints of the arm the tree's code is for (J_r 6×n, u and q n entries)."""
        return int(self.data["n_joints"])

    @property
    def n_points(self) -> int:
        """The feature points the tree's code is for."""
        return int(self.data["n_points"])

    @property
    def sha256(self) -> str:
        """The sha256 of manifest.json itself."""
        return hashlib.sha256((self.root / "manifest.json").read_bytes()).hexdigest()

    def modified_files(self, configuration: str) -> list[str]:
        """The generated files of ``configuration`` (its folder and robot/) whose sha256 differs
        from the one `vsgen derive` recorded, or that are missing (relative paths)."""
        sums = self.data.get("files")
        if not isinstance(sums, dict):
            return ["manifest.json (no file sums: derived by an older vsgen; run `vsgen derive`)"]
        bad = []
        for rel, want in sorted(sums.items()):
            if not rel.startswith((configuration + "/", "robot/")):
                continue
            path = self.root / rel
            got = hashlib.sha256(path.read_bytes()).hexdigest() if path.is_file() else "missing"
            if got != want:
                bad.append(rel)
        return bad

    def check_provenance(self, configuration: str, allow_modified: bool = False) -> list[str]:
        """Raise ProvenanceError naming the modified generated files unless ``allow_modified``;
        returns them."""
        bad = self.modified_files(configuration)
        if bad and not allow_modified:
            shown = ", ".join(bad[:5]) + (f" and {len(bad) - 5} more" if len(bad) > 5 else "")
            raise ProvenanceError(f"generated file(s) differ from what `vsgen derive` wrote "
                                  f"(sha256 in {self.root / 'manifest.json'}): {shown}; run "
                                  f"`vsgen derive` to restore them, or pass --allow-modified "
                                  f"(allow_modified=True) to run them anyway")
        return bad

    def layout(self, name: str) -> Layout:
        c = self.config(name)
        th = c["theta"]
        return Layout([t["name"] for t in th], [t["group"] for t in th], [t["point"] for t in th],
                      c["theta1"], c["theta2"])


def load_manifest(root: Path | None = None) -> Manifest:
    """The manifest, after checking that every file it names exists."""
    root = root or generated_dir()
    path = root / "manifest.json"
    if not path.exists():
        raise BackendError(f"{path} is missing: run `vsgen derive` to generate the functions")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise BackendError(f"{path} is not valid JSON ({exc}); regenerate with `vsgen derive`") from None
    for key in ("n_joints", "n_points"):
        if not isinstance(data.get(key), int):
            raise BackendError(f"{path} has no '{key}' (derived by an older vsgen): run "
                               f"`vsgen derive` to regenerate {root}")
    for name, c in data.get("configurations", {}).items():
        for fn, spec in c["functions"].items():
            if not (root / name / spec["file"]).exists():
                raise BackendError(f"manifest names {name}/{spec['file']} for '{fn}', but the file is "
                                   f"missing: the manifest does not match generated/; run `vsgen derive`")
        for src in c["c_sources"] + c["c_headers"] + [c["numpy_module"]]:
            if not (root / name / src).exists():
                raise BackendError(f"manifest names {name}/{src}, but the file is missing; run `vsgen derive`")
    for fn, rel in data.get("robot", {}).get("functions", {}).items():
        if not (root / rel).exists():
            raise BackendError(f"manifest names {rel} for the robot function '{fn}', but the file is "
                               f"missing: the manifest does not match generated/; run `vsgen derive`")
    return Manifest(root, data)
