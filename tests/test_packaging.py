"""``pip install .`` (not editable): the wheel holds conf/ and its console scripts run anywhere.

The last test builds the wheel from a copy of the sources (so no build/ or egg-info lands in
the checkout), installs it with ``--no-deps`` into a temporary target (the dependencies come
from this environment's site-packages) and runs the installed ``ustar-generate`` from another
directory: first ``--help``, then a tiny JSBSim generation. It takes about 30 s on 2 shared
cores, so it stays in the default suite (``-m "not jsbsim"`` skips it).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from tests.conftest import TINY_DATASET
from tests.synthetic import TINY_COUNTS

ROOT = Path(__file__).resolve().parents[1]
#: What a wheel is built from (pyproject.toml names README.md as the long description).
SOURCES = ("pyproject.toml", "README.md", "ustar", "conf")
SCRIPTS = ("ustar-train", "ustar-eval", "ustar-generate", "ustar-verify", "ustar-px4",
           "ustar-export")


def test_every_package_is_in_the_wheel_list() -> None:
    """The explicit package list of pyproject.toml names every folder of ustar/ with an __init__.py.

    find cannot add the mapped ustar.conf, so the list is kept by hand.
    """
    tomllib = pytest.importorskip("tomllib")
    tool = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    found = {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "ustar").rglob(
        "__init__.py") if "__pycache__" not in p.parts}
    assert set(tool["packages"]) == found | {"ustar.conf"}
    assert tool["package-dir"] == {"ustar.conf": "conf"}
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert sorted(scripts) == sorted(SCRIPTS)


def test_an_installed_package_reads_its_packaged_configs(tmp_path: Path) -> None:
    """Without a checkout beside ustar/, CONF_DIR is the package's ustar.conf folder."""
    fake = tmp_path / "site" / "ustar"
    shutil.copytree(ROOT / "ustar", fake, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "conf", fake / "conf", ignore=shutil.ignore_patterns("__pycache__"))
    out = subprocess.run(
        [sys.executable, "-c", "import ustar.data.generate as g; print(g.CONF_DIR)"],
        cwd=tmp_path, capture_output=True, text=True, timeout=120,
        env={**os.environ, "PYTHONPATH": str(tmp_path / "site")})
    assert out.returncode == 0, out.stderr[-2000:]
    assert Path(out.stdout.strip()) == fake / "conf"


@pytest.mark.jsbsim
def test_wheel_installs_and_generates_from_another_directory(tmp_path: Path) -> None:
    src = tmp_path / "src"
    src.mkdir()
    for name in SOURCES:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(ROOT / name, src / name)
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(src), "--no-deps",
                    "--no-build-isolation", "-q", "-w", str(wheels)],
                   check=True, capture_output=True, timeout=300)
    (wheel,) = wheels.glob("ustar-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    shipped = {f"ustar/conf/{p.relative_to(src / 'conf').as_posix()}"
               for p in (src / "conf").rglob("*.yaml")}
    assert shipped and shipped <= names  # every config, from the one conf/ folder
    assert "ustar/conf/__init__.py" in names and not any(n.startswith("conf/") for n in names)

    target = tmp_path / "target"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target",
                    str(target), str(wheel)], check=True, capture_output=True, timeout=300)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {**os.environ, "PYTHONPATH": str(target), "OMP_NUM_THREADS": "1"}
    script = str(target / "bin" / "ustar-generate")

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, *args], cwd=elsewhere, env=env,
                              capture_output=True, text=True, timeout=300)

    where = run("-c", "import ustar.data.generate as g; print(g.__file__); print(g.CONF_DIR)")
    module, conf = where.stdout.split()
    assert Path(module).is_relative_to(target) and Path(conf) == target / "ustar" / "conf"

    helped = run(script, "--help")
    assert helped.returncode == 0, helped.stderr[-2000:]
    assert "generator" in helped.stdout.lower() or "episode_s" in helped.stdout

    made = run(script, "root=tiny", *TINY_DATASET, "workers=1", "progress=false")
    assert made.returncode == 0, made.stderr[-2000:]
    assert (elsewhere / "tiny" / "manifest.json").is_file()
    episodes = list((elsewhere / "tiny").rglob("episode_*.parquet"))
    assert len(episodes) == sum(TINY_COUNTS.values())
