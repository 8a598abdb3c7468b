"""A non-editable install (``pip install --target``, away from the source tree) runs ``pneu``,
builds the firmware from its installed sources and starts a node: nothing is read from the
checkout (issue 19.6)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

REPOSITORY = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The package installed into a folder of its own."""
    target = tmp_path_factory.mktemp("install") / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                    "--target", str(target), str(REPOSITORY)], check=True, capture_output=True, timeout=600)
    return target


def _environment(installed: Path, tmp_path: Path, base: dict[str, str] | None = None) -> dict[str, str]:
    env = dict(base if base is not None else os.environ)
    env.pop("PNEU_CONFIG_DIR", None)
    env.pop("PNEU_FIRMWARE_DIR", None)
    # The installed copy comes first on the path, ahead of the venv's editable checkout.
    env["PYTHONPATH"] = str(installed)
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache")
    return env


def _run(installed: Path, tmp_path: Path, *command: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(list(command), cwd=tmp_path, env=_environment(installed, tmp_path), text=True,
                          capture_output=True, timeout=timeout, check=False)


def test_installed_package_reads_nothing_from_the_checkout(installed: Path, tmp_path: Path) -> None:
    probe = _run(installed, tmp_path, sys.executable, "-c",
                 "import pneu_ros, pneu_ros.config as c, pneu_ros.actuate.protocol as p;"
                 "print(pneu_ros.__file__); print(c.config_dir()); print(p.FIRMWARE_DIR)")
    assert probe.returncode == 0, probe.stderr
    package, config, firmware = probe.stdout.split()
    assert Path(package).is_relative_to(installed)
    assert Path(config) == installed / "share" / "pneu_ros" / "config"
    assert Path(firmware) == installed / "share" / "pneu_ros" / "firmware"
    help_text = _run(installed, tmp_path, str(installed / "bin" / "pneu"), "--help")
    assert help_text.returncode == 0 and "design" in help_text.stdout, help_text.stderr


def test_installed_firmware_builds_into_a_cache_not_into_share(installed: Path, tmp_path: Path) -> None:
    build = _run(installed, tmp_path, str(installed / "bin" / "pneu"), "firmware", "build", timeout=600)
    assert build.returncode == 0, build.stdout + build.stderr
    built = tmp_path / "cache" / "pneu_ros" / "firmware"
    assert (built / "valve_array.hex").is_file() and (built / "pneu_sim").is_file()
    assert not (installed / "share" / "pneu_ros" / "firmware" / "build").exists()


def test_installed_node_starts_and_stops(installed: Path, tmp_path: Path, ros) -> None:
    log = tmp_path / "node.log"
    proc = subprocess.Popen([str(installed / "bin" / "pose_sequencer_node")], cwd=tmp_path,
                            env=_environment(installed, tmp_path, ros.env), stdout=log.open("wb"),
                            stderr=subprocess.STDOUT)
    try:
        probe = ros.node("probe")
        assert ros.spin_until(lambda: "pose_sequencer_node" in probe.get_node_names(), timeout=60.0), \
            log.read_text(errors="replace")
    finally:
        proc.send_signal(signal.SIGINT)
        code = proc.wait(30)
    assert code == 0, log.read_text(errors="replace")
