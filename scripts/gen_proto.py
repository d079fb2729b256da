"""Regenerate relattr_viz/mcapio/_pb/*_pb2.py from schemas/relattr_viz/*.proto.

The .proto files in schemas/ are the source of truth; the generated modules are committed so that
users need no protobuf compiler. Needs the dev extra (grpcio-tools). Usage:
    python scripts/gen_proto.py [OUT_DIR]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from grpc_tools import protoc  # type: ignore[import-untyped]


def main() -> int:
    root = Path(__file__).resolve().parents[1]
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", nargs="?", type=Path, default=root / "relattr_viz" / "mcapio" / "_pb")
    out = parser.parse_args().out
    out.mkdir(parents=True, exist_ok=True)
    include = Path(protoc.__file__).parent / "_proto"
    protos = sorted((root / "schemas" / "relattr_viz").glob("*.proto"))
    args = [
        "protoc",
        f"-I{root / 'schemas'}",
        f"-I{include}",
        f"--python_out={out}",
        f"--pyi_out={out}",
        *[str(p.relative_to(root / "schemas")) for p in protos],
    ]
    rc = protoc.main(args)
    if rc != 0:
        return int(rc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
