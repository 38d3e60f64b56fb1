"""The core's record layout table (`_core.record_layouts()`, src/core/launch_arrays.cpp)
names every field of every record's C++ struct, so no Python or WGSL view of a record
can miss one: the structs are read from their headers, their members flattened through
the nested structs, and compared with the table (the offsets themselves are the
compiler's; tests/test_nvrtc.py checks that the GPU compiler lays them out alike)."""

from __future__ import annotations

import pathlib
import re

from lfdvr import _core

ROOT = pathlib.Path(__file__).resolve().parents[1]
HEADERS = [*(ROOT / "src" / "lfdvr" / "kernels").glob("*.h"), ROOT / "src" / "core" / "core.h"]
STRUCT = re.compile(r"(?<!template <typename T>\n)struct\s+(\w+)\s*\{(.*?)\n\};", re.S)
DECL = re.compile(r"^(?:const\s+)?([\w:]+)\s*\*?\s*(.+)$", re.S)


def structs() -> dict[str, list[tuple[str, str]]]:
    """{struct: [(member type, member name), ...]} of the headers (data members only)."""
    out: dict[str, list[tuple[str, str]]] = {}
    for path in HEADERS:
        text = re.sub(r"//[^\n]*", "", path.read_text())
        for name, body in STRUCT.findall(text):
            if "(" in body:  # a struct with member functions is not a record
                continue
            members = []
            for decl in body.split(";"):
                m = DECL.match(" ".join(decl.split()))
                if m:
                    for var in m.group(2).split(","):
                        members.append((m.group(1), re.sub(r"\[.*", "", var).strip()))
            out[name] = members
    return out


def leaves(name: str, table: dict, prefix: str = "") -> set[str]:
    """The record's members as dotted paths down to non-struct types (padding left out)."""
    out = set()
    for kind, member in table[name]:
        if member.startswith("pad"):
            continue
        path = f"{prefix}{member}"
        out |= leaves(kind, table, path + ".") if kind in table else {path}
    return out


def test_the_layout_table_names_every_member_of_every_record():
    table = structs()
    layouts = _core.record_layouts()
    assert {"LaunchParams", "BrickLaunch", "EntryLaunch", "SubBuffer", "PlanEntry"} <= set(layouts)
    for name, (_, fields) in layouts.items():
        assert name in table, f"no struct {name} in the headers"
        named = {f[4] for f in fields}
        assert named == leaves(name, table), (
            f"{name}: the table lacks {sorted(leaves(name, table) - named)}, "
            f"names {sorted(named - leaves(name, table))} the struct does not have"
        )
