"""The compiled control step's disk cache is never served after the code behind it changed."""
from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

from stages.simulate import compiled as compiled_module
from stages.simulate.compiled import package_stamp, source_tree_stamp
from stages.simulate.fleet import apply_commands


def test_compiled_functions_are_stamped_with_the_whole_package():
    assert apply_commands._cache._impl.locator.get_source_stamp() == package_stamp()


def test_stamp_changes_when_any_module_of_the_package_changes(tmp_path):
    for module in Path(compiled_module.__file__).parent.glob("*.py"):
        shutil.copy(module, tmp_path)
    assert source_tree_stamp(tmp_path) == package_stamp()
    (tmp_path / "vehicle.py").write_text((tmp_path / "vehicle.py").read_text() + "\n# edited\n")
    assert source_tree_stamp(tmp_path) != package_stamp()


def test_an_edit_to_a_constant_in_another_module_recompiles_its_users(tmp_path):
    """Numba's own stamp is the defining file: ``caller`` would serve ``LIMIT``'s old value."""
    package = tmp_path / "pkg"
    package.mkdir()
    shutil.copy(compiled_module.__file__, package / "compiled.py")
    (package / "__init__.py").write_text("")
    (package / "limits.py").write_text("LIMIT = 1.0\n")
    (package / "caller.py").write_text(
        "from pkg.compiled import compiled\nfrom pkg.limits import LIMIT\n\n\n"
        "@compiled\ndef limited(value):\n    return min(value, LIMIT)\n"
    )
    script = "from pkg.caller import limited; print(limited(5.0), limited.stats.cache_hits.total())"
    run = [sys.executable, "-c", script]

    def limited_and_cache_hits() -> list[str]:
        return subprocess.run(run, cwd=tmp_path, capture_output=True, text=True, check=True).stdout.split()

    assert limited_and_cache_hits() == ["1.0", "0"]
    assert limited_and_cache_hits() == ["1.0", "1"]  # served from the disk cache
    (package / "limits.py").write_text("LIMIT = 2.0\n")
    assert limited_and_cache_hits() == ["2.0", "0"]


def test_without_a_writable_cache_directory_the_step_still_compiles(monkeypatch):
    monkeypatch.setattr(compiled_module._PackageCacheImpl, "_locator_classes", [])  # no directory will do

    @compiled_module.compiled
    def doubled(value):
        return 2.0 * value

    assert doubled(1.5) == 3.0
    assert not doubled.stats.cache_path  # nothing cached, nothing read
