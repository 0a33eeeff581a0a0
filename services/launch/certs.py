"""Certificates for the split deployment: a small CA, and a key + certificate per owner.

A certificate's common name is its owner's identity on the routers (`robot`, `offboard`, a
node's name, `operator`); a router's certificate also names the addresses it is reached at.
A split fleet (`robots`) names each robot laptop's router and users after their robot
(`robot@r1`, `depth_capture@r1`, `operator@r1`) and the offboard PC's per-robot nodes after
the robot they serve (`navigator@r1`), so that one robot's certificate is nobody on another
robot's router. Every file is written 0600. `python -m services.launch.secrets` is the
command line.
"""

from __future__ import annotations

import datetime
import ipaddress
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from common.errors import ConfigError
from services.launch.graph import load_profile
from services.launch.naming import DEFAULT_DIR as DEFAULT_DIR
from services.launch.naming import fleet_of as fleet_of
from services.launch.naming import secrets_dir as secrets_dir

ROUTERS = ("robot", "offboard")  # the routers' common names, one per machine
PROFILES = {"robot": "split-robot", "offboard": "split-offboard"}
PEOPLE = "operator"  # people and their tools: the graph's external node
DEFAULT_ROBOT_ADDRESS = "kinbot-robot.local"
LOCAL = ("localhost", "127.0.0.1")  # each machine's services reach their router here
CA_DAYS = 3650
CERT_DAYS = 825


def side_users(side: str) -> list[str]:
    """The users of one machine's router: the nodes its profile runs (but the router) and people."""
    graph = load_profile(PROFILES[side])
    return [n for n in graph.nodes if n != "router"] + [PEOPLE]


def all_users() -> list[str]:
    return list(dict.fromkeys(u for side in ROUTERS for u in side_users(side)))


def of_robot(name: str, robot: str) -> str:
    """A robot laptop's router or user in a split fleet: `robot@r1`, `sim@r1`."""
    return f"{name}@{robot}"


def fleet_users(side: str, robots: list[str]) -> list[str]:
    """The certificates' common names of one side's users in a split fleet: every robot
    laptop's users after its robot; offboard, the per-robot nodes once per robot (as the
    launcher names their instances) when there are several, the site nodes and people once."""
    if side == "robot":
        return [of_robot(u, r) for r in robots for u in side_users(side)]
    graph = load_profile(PROFILES[side])
    out = []
    for u in side_users(side):
        if u in graph.nodes and graph.nodes[u].per == "robot" and len(robots) > 1:
            out += [of_robot(u, r) for r in robots]
        else:
            out.append(u)
    return out


def robot_router(root: Path, robot: str) -> str:
    """The robot router's common name on this folder: `robot@<robot>` when the folder holds
    that robot's own certificates (a split fleet), else `robot`."""
    own = of_robot("robot", robot)
    return own if Files(root).cert(own).exists() else "robot"


def fleet_addresses(given: Iterable[str] | None, robots: list[str]) -> dict[str, list[str]]:
    """`r1=10.0.0.5` entries -> each robot's router addresses (default kinbot-<robot>.local)."""
    out: dict[str, list[str]] = {r: [] for r in robots}
    for entry in given or ():
        robot, sep, address = entry.partition("=")
        if not sep or not address:
            raise ConfigError(f"robot address {entry!r}: a fleet's names its robot, as r1=10.0.0.5")
        if robot not in out:
            raise ConfigError(f"robot address {entry!r}: {robot} is not one of {robots}")
        out[robot].append(address)
    return {r: a or [f"kinbot-{r}.local"] for r, a in out.items()}


@dataclass(frozen=True)
class Files:
    """Where one owner's certificate and key live in a secrets folder."""

    root: Path

    @property
    def ca_cert(self) -> Path:
        return self.root / "ca.pem"

    @property
    def ca_key(self) -> Path:
        return self.root / "ca.key"

    def cert(self, name: str) -> Path:
        return self.root / f"{name}.pem"

    def key(self, name: str) -> Path:
        return self.root / f"{name}.key"


def write_private(path: Path, data: bytes) -> None:
    """Write `data` to `path`, readable by its owner only (created 0600, never wider)."""
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    tmp = path.with_suffix(path.suffix + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(tmp, 0o600)
    os.replace(tmp, path)


def _new_key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )


def _name(cn: str) -> x509.Name:
    return x509.Name(
        [
            x509.NameAttribute(NameOID.ORGANIZATION_NAME, "kinbot"),
            x509.NameAttribute(NameOID.COMMON_NAME, cn),
        ]
    )


def _san(addresses: Iterable[str]) -> x509.SubjectAlternativeName:
    names: list[x509.GeneralName] = []
    for a in dict.fromkeys(addresses):
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(a)))
        except ValueError:
            names.append(x509.DNSName(a))
    return x509.SubjectAlternativeName(names)


def _now() -> datetime.datetime:
    return datetime.datetime.now(datetime.timezone.utc)


def new_ca(files: Files, cn: str = "kinbot CA") -> None:
    key = _new_key()
    name = _name(cn)
    cert = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(_now() - datetime.timedelta(minutes=5))
        .not_valid_after(_now() + datetime.timedelta(days=CA_DAYS))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=False,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                key_cert_sign=True,
                crl_sign=True,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), False)
        .sign(key, hashes.SHA256())
    )
    write_private(files.ca_key, _key_pem(key))
    write_private(files.ca_cert, cert.public_bytes(serialization.Encoding.PEM))


def issue(files: Files, cn: str, addresses: Iterable[str] = (), server: bool = False) -> None:
    """A fresh key and a certificate for `cn` signed by the folder's CA. `server`: it also
    listens (a router), so it names `addresses` and may authenticate as a TLS server."""
    ca_key = serialization.load_pem_private_key(files.ca_key.read_bytes(), None)
    ca_cert = x509.load_pem_x509_certificate(files.ca_cert.read_bytes())
    assert isinstance(ca_key, ec.EllipticCurvePrivateKey)
    key = _new_key()
    usage = [ExtendedKeyUsageOID.CLIENT_AUTH]
    if server:
        usage.append(ExtendedKeyUsageOID.SERVER_AUTH)
    builder = (
        x509.CertificateBuilder()
        .subject_name(_name(cn))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(_now() - datetime.timedelta(minutes=5))
        .not_valid_after(_now() + datetime.timedelta(days=CERT_DAYS))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.ExtendedKeyUsage(usage), critical=False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()), False
        )
        # a router is checked against the address it is reached at; a user by its name only
        .add_extension(_san([*LOCAL, *addresses] if server else [cn]), critical=False)
    )
    cert = builder.sign(ca_key, hashes.SHA256())
    write_private(files.key(cn), _key_pem(key))
    write_private(files.cert(cn), cert.public_bytes(serialization.Encoding.PEM))


def router_addresses(root: Path, side: str) -> list[str]:
    """The addresses (SANs) the router certificate of `side` names now."""
    cert = x509.load_pem_x509_certificate(Files(root).cert(side).read_bytes())
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    return [str(v) for v in san.get_values_for_type(x509.DNSName)] + [
        str(v) for v in san.get_values_for_type(x509.IPAddress)
    ]


def common_name(cert_path: Path) -> str:
    cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
    return str(cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value)


def init(
    root: Path,
    robot_addresses: Iterable[str] | None = None,
    offboard_addresses: Iterable[str] | None = None,
    force: bool = False,
    reissue_routers: bool = False,
    robots: list[str] | None = None,
) -> list[str]:
    """Create what is missing (everything with `force`); returns the names issued. A router's
    addresses default to the ones its certificate names now (else `DEFAULT_ROBOT_ADDRESS` for
    the robot). A folder with the CA's certificate but not its key holds a machine's copied
    files: nothing can be signed there, so nothing is issued (unless `force`: a new CA).
    `robots`: a split fleet's certificates (`robot_addresses` then as `r1=HOST`)."""
    files = Files(root)
    per_robot = fleet_addresses(robot_addresses, robots) if robots else {}
    if files.ca_cert.exists() and not files.ca_key.exists() and not force:
        return []
    issued = []
    if force or not files.ca_cert.exists():
        new_ca(files)
        force = True  # certificates of another CA would not verify any more
        issued.append("ca")
    given = {"robot": robot_addresses, "offboard": offboard_addresses}
    routers = {"offboard": "offboard"} if robots else {s: s for s in ROUTERS}
    routers |= {of_robot("robot", r): r for r in per_robot}
    for name, side in routers.items():
        if force or reissue_routers or not files.cert(name).exists():
            addresses = per_robot[side] if side in per_robot else given[side]
            if addresses is None:
                kept = files.cert(name).exists() and not force
                addresses = (
                    [a for a in router_addresses(root, name) if a not in LOCAL] if kept else []
                )
                if side == "robot" and not addresses:
                    addresses = [DEFAULT_ROBOT_ADDRESS]
            issue(files, name, addresses, server=True)
            issued.append(name)
    users = [u for s in ROUTERS for u in fleet_users(s, robots)] if robots else all_users()
    for user in dict.fromkeys(users):
        if force or not files.cert(user).exists():
            issue(files, user)
            issued.append(user)
    return issued


def _routers(root: Path) -> list[str]:
    return [*ROUTERS, *(of_robot("robot", r) for r in fleet_of(root))]


def rotate(root: Path, name: str) -> None:
    """A new key and certificate for one user or router (a router keeps its addresses)."""
    robots = fleet_of(root)
    fleet = [u for s in ROUTERS for u in fleet_users(s, robots)] if robots else []
    known = [*_routers(root), *all_users(), *fleet]
    if name not in known:
        raise ConfigError(f"no user {name!r} (users: {', '.join(dict.fromkeys(known))})")
    if name in _routers(root):
        issue(Files(root), name, router_addresses(root, name), server=True)
    else:
        issue(Files(root), name)


def machine_files(root: Path, side: str, robot: str | None = None) -> list[Path]:
    """What one machine needs: the CA certificate (not its key), its router's and its users'
    certificates and keys; a split fleet's robot laptop (`robot`), that robot's own."""
    files = Files(root)
    robots = fleet_of(root)
    if side == "robot" and robots:
        if robot not in robots:
            raise ConfigError(f"a split fleet's robot files: name one of {robots} (--robot)")
        names = [of_robot("robot", robot), *fleet_users(side, [robot])]
    elif robots:
        names = [side, *fleet_users(side, robots)]
    else:
        names = [side, *side_users(side)]
    # the offboard PC of a fleet: the robot routers' certificates (never their keys) say which
    # robots it links to
    routers = [files.cert(of_robot("robot", r)) for r in robots] if side == "offboard" else []
    return [files.ca_cert, *routers] + [p for n in names for p in (files.cert(n), files.key(n))]
