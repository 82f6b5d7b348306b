"""Data flows one way (STYLE R1/R8): each edge module imports only what it consumes; adapters are unique."""

from __future__ import annotations

import ast
from pathlib import Path

EDGE = Path(__file__).resolve().parents[2] / "edge"

# Stage order: a module may import stages to its left (and the shared foundations), never to its right.
ORDER = ["samples", "moticon_export", "sources", "i2c", "orientation", "foot_odometry", "window", "root_fusion",
         "model_frame", "pose", "model", "pose_stream", "heading_fusion", "pelvis_heading", "foot_lock", "pose_filter",
         "pose_worker", "gait", "gait_report", "sinks", "recording", "control", "status", "sd_notify", "cli"]  # fmt: skip
# Shared foundations any stage may use (types, config, errors, skeleton and rotation/kinematics math).
FOUNDATION = {"edge", "edge.config", "edge.errors", "edge.skeleton", "edge.samples", "edge.rotations",
              "edge.kinematics"}  # fmt: skip
WIRING = {"edge.run", "edge.bench", "edge.soak", "edge.orientation_report", "edge.odometry_report"}
ADAPTERS = {"imufusion": "edge.orientation", "onnxruntime": "edge.model", "pythonosc": "edge.sinks",
            "smbus2": "edge.i2c.bus", "serial": None}  # fmt: skip


def _modules() -> dict[str, set[str]]:
    out = {}
    for path in EDGE.rglob("*.py"):
        rel = path.relative_to(EDGE.parent).with_suffix("")
        name = ".".join(p for p in rel.parts if p != "__init__")
        imports = set()
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module:
                imports.add(node.module)
            elif isinstance(node, ast.Import):
                imports.update(a.name for a in node.names)
        out[name] = imports
    return out


def _stage(module: str) -> int | None:
    parts = module.split(".")
    if len(parts) < 2 or parts[0] != "edge":
        return None
    head = parts[1].removesuffix("_report")
    return ORDER.index(head) if head in ORDER else None


def test_every_edge_module_has_a_stage_or_is_wiring_or_a_foundation() -> None:
    """A module in none of them was skipped by the import-order check below (foot_odometry and root_fusion were)."""
    modules = _modules()
    assert {"edge.run", "edge.orientation", "edge.window", "edge.pose_stream", "edge.sinks.osc_transport"} <= set(modules)
    unplaced = sorted(m for m in modules if m not in WIRING | FOUNDATION and _stage(m) is None)
    assert not unplaced, f"place these in ORDER, WIRING or FOUNDATION: {unplaced}"


def test_edge_modules_import_only_upstream_stages() -> None:
    for module, imports in _modules().items():
        if module in WIRING:
            continue
        mine = _stage(module)
        for imp in imports:
            theirs = _stage(imp)
            if imp in FOUNDATION or theirs is None or mine is None:
                continue
            assert theirs <= mine, f"{module} imports downstream {imp}"
        assert not any(i.startswith(("torch", "training", "s2m")) for i in imports), module


def test_third_party_libraries_have_one_adapter_each() -> None:
    for module, imports in _modules().items():
        for lib, owner in ADAPTERS.items():
            if any(i == lib or i.startswith(lib + ".") for i in imports):
                assert owner is not None and module.startswith(owner), f"{module} imports {lib}"
