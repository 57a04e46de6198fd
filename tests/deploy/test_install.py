"""`deploy/install.sh` into a scratch root: install, re-run, update, roll back, uninstall.

The offline path is the one tested: a wheelhouse built from this checkout (``pip wheel``, as
on a connected machine), then ``install.sh --root R --wheelhouse W``. A second version is a
copy of the checkout with another version number. Nothing touches the running system: with
``--root`` the script adds no user, starts nothing and enables units with
``systemctl --root`` (offline). The installed unit files pass ``systemd-analyze verify`` with
their paths pointed into the scratch root.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import stat
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
INSTALL = ROOT / "deploy" / "install.sh"

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not installed"),
]


def _version(tree: Path) -> str:
    m = re.search(r'^version = "([^"]+)"', (tree / "pyproject.toml").read_text(), re.M)
    assert m
    return m.group(1)


@dataclass
class Sources:
    wheelhouse: Path
    v1: Path
    v2: Path
    tls: Path
    """The board's TLS material: CA certificate, controller certificate and key."""
    site_tls: Path
    """make-certs.sh's output as it is: with the CA's private key."""


def _source_files() -> list[str]:
    """The checkout's files (``git ls-files``); in the compiled build's test tree, which is not
    a git checkout, the list scripts/build-compiled.sh copied into it."""
    listed = ROOT / ".source-files"
    if listed.is_file():
        return listed.read_text().split()
    return subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard"],
        cwd=ROOT, capture_output=True, text=True, check=True,
    ).stdout.split()  # fmt: skip


def _copy_tree(dst: Path, version: str) -> Path:
    files = _source_files()
    for f in files:
        src = ROOT / f
        if src.is_file():
            (dst / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst / f)
    pp = dst / "pyproject.toml"
    pp.write_text(re.sub(r'^version = ".*"', f'version = "{version}"', pp.read_text(), flags=re.M))
    return dst


@pytest.fixture(scope="module")
def sources(tmp_path_factory: pytest.TempPathFactory) -> Sources:
    base = tmp_path_factory.mktemp("install-src")
    wh = base / "wheelhouse"
    v2 = _copy_tree(base / "v2", _version(ROOT) + ".post1")
    for tree, deps in ((ROOT, True), (v2, False)):
        cmd = [sys.executable, "-m", "pip", "wheel", "--quiet", "-w", str(wh), str(tree)]
        subprocess.run(cmd if deps else [*cmd, "--no-deps"], check=True, timeout=600)
    site = base / "site-tls"
    subprocess.run(
        ["sh", str(ROOT / "deploy/zenoh/make-certs.sh"), str(site)],
        check=True, capture_output=True, timeout=60,
    )  # fmt: skip
    board = site / "board"  # what make-certs.sh sets apart for a board
    assert sorted(p.name for p in board.iterdir()) == ["ca.pem", "controller.key", "controller.pem"]
    assert (site / "ca-private/ca.key").exists() and not (site / "ca.key").exists()
    return Sources(wh, ROOT, v2, board, site)


def _install(tree: Path, root: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["sh", str(tree / "deploy/install.sh"), "--root", str(root), *args],
        capture_output=True, text=True, timeout=600,
        # offline (the wheelhouse only), and no PYTHONPATH: a board has none, and the compiled
        # build's test tree on it would make pip see this project as installed already
        env={**{k: v for k, v in os.environ.items() if k != "PYTHONPATH"}, "PIP_NO_INDEX": "1"},
    )  # fmt: skip


def _tree_state(root: Path) -> dict[str, tuple[int, int]]:
    """Every file below root/etc and root/opt/pss (not the venvs): (size, mtime_ns)."""
    out = {}
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root).as_posix()
        if "/venv/" in rel or not (p.is_file() or p.is_symlink()):
            continue
        st = p.lstat()
        out[rel] = (st.st_size, st.st_mtime_ns)
    return out


@pytest.fixture
def root(tmp_path: Path) -> Iterator[Path]:
    r = tmp_path / "root"
    r.mkdir()
    yield r


def _verify_units(root: Path, tmp: Path) -> None:
    if shutil.which("systemd-analyze") is None:
        pytest.skip("systemd-analyze not installed (.ci/run installs systemd)")
    units = root / "etc/systemd/system"
    for name, inst in (
        ("pss-controller@.service", "pss-controller@1.service"),
        ("pss-can-setup@.service", "pss-can-setup@can0.service"),
        ("pss-cpu-idle.service", "pss-cpu-idle.service"),
    ):
        text = (units / name).read_text()
        text = text.replace("/opt/pss/", f"{root}/opt/pss/").replace(
            "/etc/pss/", f"{root}/etc/pss/"
        )
        (tmp / inst).write_text(text)
        r = subprocess.run(
            ["systemd-analyze", "verify", str(tmp / inst)],
            capture_output=True,
            text=True,
            timeout=60,
        )
        out = (r.stdout + r.stderr).strip()
        assert r.returncode == 0 and not out, f"{inst}: {out}"


def test_install_twice_update_rollback_uninstall(
    sources: Sources, root: Path, tmp_path: Path
) -> None:
    v1, v2 = _version(sources.v1), _version(sources.v2)
    wh = ("--wheelhouse", str(sources.wheelhouse))
    first = _install(
        sources.v1, root, *wh, "--tls", str(sources.tls), "--listen", "127.0.0.1:7447", "1", "2"
    )
    assert first.returncode == 0, first.stderr + first.stdout
    opt, etc = root / "opt/pss", root / "etc/pss"
    assert os.readlink(opt / "current") == v1 and not (opt / "previous").exists()
    assert (opt / v1 / ".complete").exists()
    pss = opt / "current/venv/bin/pss"
    ver = subprocess.run([str(pss), "--version"], capture_output=True, text=True, timeout=60)
    assert ver.stdout.strip() == f"pss {v1}"
    # the board has the core only: no matplotlib, no rich
    probe = subprocess.run(
        [str(opt / "current/venv/bin/python"), "-c", "import matplotlib"], capture_output=True
    )
    assert probe.returncode != 0
    study = subprocess.run(
        [str(pss), "study", "modes", "smib-normal-load"], capture_output=True, text=True
    )
    assert study.returncode == 2 and "pip install 'fln-apss[studies]'" in study.stderr
    size_mb = sum(f.stat().st_size for f in (opt / v1 / "venv").rglob("*") if f.is_file()) / 1e6
    print(f"board venv: {size_mb:.0f} MB")
    # configs: one per unit, checked; fresh units stay disabled and start in OFF
    for u in (1, 2):
        text = (etc / f"unit-{u}.yaml").read_text()
        assert f"unit: {u}\n" in text and f"mode-unit-{u}.json" in text
        assert 'initial: "off"' in text and "config_file: /etc/pss/zenoh-controller.json5" in text
    assert "systemctl enable --now pss-controller@1 pss-controller@2" in first.stdout
    assert not list((root / "etc/systemd/system").glob("multi-user.target.wants/pss-controller@*"))
    wants = root / "etc/systemd/system/sys-subsystem-net-devices-can0.device.wants"
    assert (wants / "pss-can-setup@can0.service").is_symlink()
    # TLS: placeholders substituted, key for the service user only, no CA key
    zcfg = (etc / "zenoh-controller.json5").read_text()
    assert (
        "@" not in zcfg and "tls/127.0.0.1:7447" in zcfg and "/etc/pss/tls/controller.key" in zcfg
    )
    assert stat.S_IMODE((etc / "tls/controller.key").stat().st_mode) == 0o400
    assert stat.S_IMODE((etc / "tls").stat().st_mode) == 0o750
    assert not (etc / "tls/ca.key").exists()
    _verify_units(root, tmp_path)

    before = _tree_state(root)
    again = _install(sources.v1, root, *wh, "1", "2")
    assert again.returncode == 0, again.stderr
    assert f"version {v1} already installed" in again.stdout
    assert _tree_state(root) == before  # idempotent: nothing rewritten, nothing nested
    assert not (opt / v1 / "deploy/deploy").exists()

    (etc / "unit-1.yaml").write_text((etc / "unit-1.yaml").read_text() + "# reviewed\n")
    upd = _install(sources.v2, root, *wh, "1", "2")
    assert upd.returncode == 0, upd.stderr
    assert os.readlink(opt / "current") == v2 and os.readlink(opt / "previous") == v1
    assert (etc / "unit-1.yaml").read_text().endswith("# reviewed\n")  # never overwritten
    assert sorted(p.name for p in opt.iterdir()) == sorted([v1, v2, "current", "previous"])

    back = subprocess.run(
        ["sh", str(INSTALL), "--root", str(root), "--rollback"], capture_output=True, text=True
    )
    assert back.returncode == 0, back.stderr
    assert os.readlink(opt / "current") == v1 and os.readlink(opt / "previous") == v2
    ver = subprocess.run([str(pss), "--version"], capture_output=True, text=True, timeout=60)
    assert ver.stdout.strip() == f"pss {v1}"

    gone = subprocess.run(
        ["sh", str(INSTALL), "--root", str(root), "--uninstall"], capture_output=True, text=True
    )
    assert gone.returncode == 0, gone.stderr
    assert not opt.exists() and (etc / "unit-1.yaml").exists()
    assert not (root / "etc/systemd/system/pss-controller@.service").exists()


def test_install_refuses_the_ca_key_and_bad_arguments(sources: Sources, root: Path) -> None:
    r = _install(sources.v1, root, "--tls", str(sources.site_tls))
    assert r.returncode == 2 and "ca.key" in r.stderr and "off the boards" in r.stderr
    assert not (root / "opt").exists()  # refused before anything was installed
    r = _install(sources.v1, root, "--bitrate", "fast")
    assert r.returncode == 2 and "--bitrate" in r.stderr
    r = _install(sources.v1, root, "--rollback")
    assert r.returncode == 2 and "no previous version" in r.stderr


def test_fresh_board_config_starts_off_and_is_valid() -> None:
    from firmware_py.service.config import load_service_config

    cfg = load_service_config(ROOT / "deploy/unit-1.yaml")
    assert cfg.operating_mode.path == "/var/lib/pss/mode-unit-1.json"
    assert cfg.operating_mode.initial == "off"
    assert cfg.bus.bitrate == 500000
    env = dict(
        line.split("=", 1)
        for line in (ROOT / "deploy/board.env").read_text().splitlines()
        if line and not line.startswith("#")
    )
    assert env["PSS_CAN_BITRATE"] == str(cfg.bus.bitrate)
    assert env["PSS_CAN_CHANNEL"] == cfg.bus.channel
    assert [int(env["PSS_RT_CPU"])] == list(cfg.realtime.cpu_affinity)
    assert json.dumps(cfg.as_mapping()["operating_mode"])  # in the resolved config
