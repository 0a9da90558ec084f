"""Print the oldest versions the package declares it supports, one ``name==version`` a line.

Reads ``pyproject.toml``: the runtime dependencies and the given extras (default ``test``,
following ``foodvision[...]`` self-references).  Every ``>=`` floor becomes an ``==`` pin;
a requirement without a floor is printed unchanged (pip resolves it), so that a
dependency added later is covered without editing this script.  Environment markers are
kept.  Used by ``.ci/run`` to run the suite against the declared minimum versions.

Usage: ``python3 .ci/min_requirements.py [pyproject.toml] [extra ...] > min.txt``.
"""

from __future__ import annotations

import re
import sys
import tomllib
from pathlib import Path

_REQ = re.compile(r"^\s*(?P<name>[A-Za-z0-9][A-Za-z0-9._-]*)\s*(?P<extras>\[[^\]]*\])?\s*"
                  r"(?P<spec>[^;]*?)\s*(?P<marker>;.*)?$")


def pin(requirement: str) -> str:
    """``name[extras]>=X,<Y ; marker`` -> ``name[extras]==X ; marker`` (unchanged without ``>=``)."""
    m = _REQ.match(requirement)
    if m is None:
        raise ValueError(f"requirement {requirement!r} is not of the form 'name[extras] specifiers ; marker'")
    floors = [s.strip()[2:].strip() for s in m["spec"].split(",") if s.strip().startswith(">=")]
    if not floors:
        return requirement.strip()
    if len(floors) > 1:
        raise ValueError(f"requirement {requirement!r} has {len(floors)} '>=' floors; expected one")
    return f"{m['name']}{m['extras'] or ''}=={floors[0]}{(' ' + m['marker']) if m['marker'] else ''}"


def requirements(pyproject: Path, extras: list[str]) -> list[str]:
    """The pinned runtime dependencies and those of ``extras`` (recursively), in declaration order."""
    project = tomllib.loads(pyproject.read_text())["project"]
    name = project["name"].lower()
    optional = project.get("optional-dependencies", {})
    out: list[str] = [pin(r) for r in project.get("dependencies", [])]
    todo, seen = list(extras), set()
    while todo:
        extra = todo.pop(0)
        if extra in seen:
            continue
        if extra not in optional:
            raise ValueError(f"extra {extra!r} is not declared in {pyproject} (declared: {sorted(optional)})")
        seen.add(extra)
        for r in optional[extra]:
            m = _REQ.match(r)
            if m and m["name"].lower() == name:          # foodvision[other] pulls in another extra
                todo.extend(e.strip() for e in (m["extras"] or "[]")[1:-1].split(",") if e.strip())
            else:
                out.append(pin(r))
    return out


def main(argv: list[str]) -> None:
    default = Path(__file__).resolve().parents[1] / "pyproject.toml"
    path = Path(argv[0]) if argv and argv[0].endswith(".toml") else default
    extras = [a for a in argv if not a.endswith(".toml")] or ["test"]
    print("\n".join(requirements(path, extras)))


if __name__ == "__main__":
    main(sys.argv[1:])
