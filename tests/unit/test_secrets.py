"""The split deployment's secrets: a CA, one certificate per router and user named by its
common name, private files, and one user's rotation leaving the others valid."""

from __future__ import annotations

import ipaddress
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.exceptions import InvalidSignature

from common.errors import ConfigError
from services.launch import certs, secrets
from services.launch.zconfig import client_path, router_path


def _cert(path: Path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(path.read_bytes())


def _signed_by_ca(root: Path, name: str) -> bool:
    ca = _cert(certs.Files(root).ca_cert)
    cert = _cert(certs.Files(root).cert(name))
    try:
        cert.verify_directly_issued_by(ca)
    except (ValueError, TypeError, InvalidSignature):
        return False
    return True


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("secrets")
    assert (
        secrets.main(
            ["--dir", str(d), "init", "--robot-address", "10.0.0.5", "--robot-address", "robot.lab"]
        )
        == 0
    )
    return d


def test_init_issues_a_certificate_per_router_and_user_named_by_its_common_name(root: Path) -> None:
    files = certs.Files(root)
    names = [*certs.ROUTERS, *certs.all_users()]
    assert {"navigator", "motor_gateway", "operator", "robot", "offboard"} <= set(names)
    for name in names:
        assert certs.common_name(files.cert(name)) == name
        assert _signed_by_ca(root, name), name
    for side in certs.ROUTERS:
        assert router_path(root, side).exists()
    for user in certs.all_users():
        assert client_path(root, user).exists()


def test_every_file_is_private(root: Path) -> None:
    for path in root.rglob("*"):
        want = 0o700 if path.is_dir() else 0o600
        assert path.stat().st_mode & 0o777 == want, path


def test_a_router_certificate_names_the_addresses_it_is_reached_at(root: Path) -> None:
    robot = certs.router_addresses(root, "robot")
    assert {"localhost", "127.0.0.1", "10.0.0.5", "robot.lab"} <= set(robot)
    san = (
        _cert(certs.Files(root).cert("robot"))
        .extensions.get_extension_for_class(x509.SubjectAlternativeName)
        .value
    )
    assert ipaddress.ip_address("10.0.0.5") in san.get_values_for_type(x509.IPAddress)
    assert "10.0.0.5" not in certs.router_addresses(root, "offboard")


def test_init_again_keeps_what_exists(root: Path) -> None:
    before = {p: p.read_bytes() for p in root.glob("*.pem")}
    assert certs.init(root) == []
    assert {p: p.read_bytes() for p in root.glob("*.pem")} == before


def test_rotate_reissues_one_user_and_the_others_keep_theirs(tmp_path: Path) -> None:
    certs.init(tmp_path)
    files = certs.Files(tmp_path)
    before = {n: files.key(n).read_bytes() for n in certs.all_users()}
    assert secrets.main(["--dir", str(tmp_path), "rotate", "navigator"]) == 0
    assert files.key("navigator").read_bytes() != before["navigator"]
    assert _signed_by_ca(tmp_path, "navigator")
    for name in set(before) - {"navigator"}:
        assert files.key(name).read_bytes() == before[name], name
    # a router keeps its addresses
    addresses = certs.router_addresses(tmp_path, "robot")
    certs.rotate(tmp_path, "robot")
    assert certs.router_addresses(tmp_path, "robot") == addresses
    with pytest.raises(ConfigError, match="no user 'intruder'"):
        certs.rotate(tmp_path, "intruder")


def test_each_machine_gets_the_ca_certificate_but_never_its_key(root: Path) -> None:
    robot = certs.machine_files(root, "robot")
    assert certs.Files(root).ca_cert in robot and certs.Files(root).ca_key not in robot
    assert certs.Files(root).key("motor_gateway") in robot
    assert certs.Files(root).key("navigator") not in robot  # an offboard user


def test_reissuing_the_routers_keeps_their_addresses_unless_new_ones_are_given(
    tmp_path: Path,
) -> None:
    certs.init(tmp_path, robot_addresses=["10.0.0.5"])
    certs.init(tmp_path, reissue_routers=True)
    assert "10.0.0.5" in certs.router_addresses(tmp_path, "robot")
    certs.init(tmp_path, robot_addresses=["10.0.0.9"], reissue_routers=True)
    now = certs.router_addresses(tmp_path, "robot")
    assert "10.0.0.9" in now and "10.0.0.5" not in now


def test_a_machine_with_copied_files_issues_nothing(tmp_path: Path) -> None:
    certs.init(tmp_path)
    certs.Files(tmp_path).ca_key.unlink()  # what the robot laptop holds
    before = {p: p.read_bytes() for p in tmp_path.glob("*.pem")}
    assert certs.init(tmp_path) == []
    assert {p: p.read_bytes() for p in tmp_path.glob("*.pem")} == before


# ---------------------------------------------------------------- a split fleet


@pytest.fixture(scope="module")
def fleet_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("fleet")
    argv = ["--dir", str(d), "init", "--robots", "r1,r2", "--robot-address", "r1=10.0.0.5"]
    assert secrets.main(argv) == 0
    return d


def test_a_fleet_gets_a_router_and_users_per_robot_and_per_robot_offboard_nodes(
    fleet_root: Path,
) -> None:
    files = certs.Files(fleet_root)
    assert certs.fleet_of(fleet_root) == ["r1", "r2"]
    for r in ("r1", "r2"):
        for name in (f"robot@{r}", f"depth_capture@{r}", f"operator@{r}", f"navigator@{r}"):
            assert certs.common_name(files.cert(name)) == name
            assert _signed_by_ca(fleet_root, name), name
    assert not files.cert("robot").exists() and not files.cert("depth_capture").exists()
    assert files.cert("planner").exists() and files.cert("operator").exists()
    assert "10.0.0.5" in certs.router_addresses(fleet_root, "robot@r1")
    assert "kinbot-r2.local" in certs.router_addresses(fleet_root, "robot@r2")
    for r in ("r1", "r2"):
        assert router_path(fleet_root, f"robot@{r}").exists()
        assert client_path(fleet_root, f"sim@{r}").exists()


def test_a_fleets_robot_laptop_gets_its_robots_files_only(fleet_root: Path) -> None:
    names = {p.name for p in certs.machine_files(fleet_root, "robot", "r2")}
    assert {"robot@r2.key", "sim@r2.key", "operator@r2.key", "ca.pem"} <= names
    assert not any("r1" in n for n in names) and "ca.key" not in names
    with pytest.raises(ConfigError, match="--robot"):
        certs.machine_files(fleet_root, "robot")
    offboard = {p.name for p in certs.machine_files(fleet_root, "offboard")}
    # the robot routers' certificates, never their keys, name the fleet on the offboard PC
    assert {"robot@r1.pem", "robot@r2.pem", "navigator@r2.key"} <= offboard
    assert "robot@r1.key" not in offboard


def test_a_fleets_robot_address_must_name_its_robot(tmp_path: Path) -> None:
    argv = ["--dir", str(tmp_path), "init", "--robots", "r1,r2", "--robot-address", "10.0.0.5"]
    assert secrets.main(argv) == 2
    with pytest.raises(ConfigError, match="r3 is not one of"):
        certs.fleet_addresses(["r3=10.0.0.7"], ["r1", "r2"])
