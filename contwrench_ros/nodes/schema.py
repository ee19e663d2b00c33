"""Generate ``config/<node>.yaml`` and the docs' parameter tables from the nodes' schemas.

``python -m contwrench_ros.nodes.schema --write`` (from the repository root)
rewrites the three shipped parameter files and the generated tables in
docs/wrench_estimator.md, docs/simulation.md and docs/haptic_bridge.md;
``--check`` (the default) lists what differs and exits 1 if anything does
(test/package/test_parameter_schema.py runs the same comparison). rclpy-free.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from contwrench_ros.online.bridge_parameters import SCHEMA as BRIDGE
from contwrench_ros.online.estimator_parameters import SCHEMA as ESTIMATOR
from contwrench_ros.online.parameters import Schema, config_yaml, replace_docs_table
from contwrench_ros.online.simulator_parameters import SCHEMA as SIMULATOR

SCHEMAS: tuple[Schema, ...] = (ESTIMATOR, SIMULATOR, BRIDGE)


def generated_files(root: Path) -> dict[Path, str]:
    """Each generated file under ``root`` and the text it should have."""
    out: dict[Path, str] = {}
    for schema in SCHEMAS:
        out[root / "config" / f"{schema.node}.yaml"] = config_yaml(schema)
    for schema in SCHEMAS:
        doc = root / "docs" / schema.doc
        out[doc] = replace_docs_table(out.get(doc) or doc.read_text(encoding="utf-8"), schema)
    return out


def drift(root: Path) -> list[Path]:
    """The generated files under ``root`` whose text differs from their schema's."""
    return [path for path, text in generated_files(root).items()
            if not path.exists() or path.read_text(encoding="utf-8") != text]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m contwrench_ros.nodes.schema", description=__doc__.split("\n")[0])
    parser.add_argument("--write", action="store_true", help="rewrite the generated files")
    parser.add_argument("--root", type=Path, default=Path.cwd(), help="repository root (default: .)")
    args = parser.parse_args(argv)
    if args.write:
        for path, text in generated_files(args.root).items():
            path.write_text(text, encoding="utf-8")
            print(f"wrote {path}")
        return 0
    stale = drift(args.root)
    for path in stale:
        print(f"{path}: differs from its schema (python -m contwrench_ros.nodes.schema --write)")
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
