"""tools/sizes.py: modules over 450 lines and functions over 80 lines, docstrings excluded."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _sizes():
    spec = importlib.util.spec_from_file_location("sizes", ROOT / "tools" / "sizes.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_long_functions_and_modules_are_found_and_docstrings_are_not_counted(tmp_path):
    sizes = _sizes()
    doc = '    """' + "\n" * 30 + '    """\n'
    short = "def short():\n" + doc + "    x = 1\n" * 79
    long = "class C:\n    def long(self):\n" + "        x = 1\n" * 81
    (tmp_path / "m.py").write_text(short + long + "\n" * 300)
    found = sizes.findings([tmp_path])
    assert len(found) == 2
    assert found[0].endswith("m.py: 494 lines (module over 450)")
    assert "C.long: 82 lines (function over 80" in found[1] and "short" not in "".join(found)


def test_the_experiments_and_the_command_line_keep_the_size_goals():
    sizes = _sizes()
    assert sizes.findings([ROOT / "safeopt" / "experiments", ROOT / "safeopt" / "cli", ROOT / "tools"]) == []
