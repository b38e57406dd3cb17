"""The compiled kernels are cached by a digest of the model sources, not by where the sources
are (model/jit.py): a copy of the same package installed elsewhere (a wheel, a colcon
install, a worktree) loads what the checkout compiled instead of compiling again."""
import json
import shutil
import subprocess
from pathlib import Path

from conftest import REPO_ROOT, VENV_PYTHON
from waiting import scaled

ONE_WINDOW = """
import json, sys
import copd_twin
from numba.core.registry import CPUDispatcher
from copd_twin.model.loop import ClosedLoop
ClosedLoop().step()
hits = misses = 0
for name, mod in list(sys.modules.items()):
    if name.startswith("copd_twin.model"):
        for obj in vars(mod).values():
            if isinstance(obj, CPUDispatcher):
                hits += sum(obj.stats.cache_hits.values())
                misses += sum(obj.stats.cache_misses.values())
print(json.dumps({"package": copd_twin.__file__, "hits": hits, "misses": misses}))
"""


def _one_window(pythonpath, cwd):
    env = {"PATH": "/usr/bin:/bin", "HOME": str(Path.home()),
           "PYTHONPATH": str(pythonpath)}
    res = subprocess.run([str(VENV_PYTHON), "-c", ONE_WINDOW], cwd=cwd, env=env,
                         capture_output=True, text=True, timeout=scaled(300),
                         stdin=subprocess.DEVNULL)
    assert res.returncode == 0, res.stderr[-3000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


def test_a_copy_of_the_package_elsewhere_loads_the_checkouts_kernels(tmp_path):
    here = _one_window(REPO_ROOT, REPO_ROOT)               # compiled (or cached) by the checkout
    assert here["package"].startswith(str(REPO_ROOT))
    elsewhere = tmp_path / "site"
    shutil.copytree(REPO_ROOT / "copd_twin", elsewhere / "copd_twin",
                    ignore=shutil.ignore_patterns("__pycache__"))
    there = _one_window(elsewhere, tmp_path)
    assert there["package"].startswith(str(elsewhere))
    assert there["hits"] > 10 and there["misses"] == 0, there
