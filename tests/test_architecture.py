"""Data flows one way: source -> pipeline -> decisions.  The camera models, the texture features,
the feature selection and the walnut pipeline modules never import the simulators (not even lazily)."""

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "foodvision"
STRICT = sorted([*(SRC / "camera").glob("*.py"), *(SRC / "texture").glob("*.py"), *(SRC / "selection").glob("*.py"),
                 *(SRC / "walnut" / n for n in ("labels.py", "protocol.py", "model.py", "segmentation.py",
                                                  "_kernels.py"))])


def _imports(path: Path) -> list[str]:
    mods = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            mods += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            mods.append(node.module)
    return mods


@pytest.mark.parametrize("path", STRICT, ids=lambda p: str(p.relative_to(SRC)))
def test_module_never_imports_the_simulators(path):
    assert path.exists()
    assert not [m for m in _imports(path) if m.startswith("foodvision.sim")]


def test_walnut_dataset_imports_the_generator_only_inside_synthesize():
    tree = ast.parse((SRC / "walnut" / "dataset.py").read_text())
    top = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    assert not [n for n in top if isinstance(n, ast.ImportFrom) and (n.module or "").startswith("foodvision.sim")]
