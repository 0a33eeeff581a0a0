"""Certificates for the split deployment: a small CA, and a key + certificate per owner.

A certificate's common name is its owner's identity on the routers (`robot`, `offboard`, a
node's name, `operator`); a router's certificate also names the addresses it is reached at.
Every file is written 0600. `python -m services.launch.secrets` is the command line.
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
) -> list[str]:
    """Create what is missing (everything with `force`); returns the names issued. A router's
    addresses default to the ones its certificate names now (else `DEFAULT_ROBOT_ADDRESS` for
    the robot). A folder with the CA's certificate but not its key holds a machine's copied
    files: nothing can be signed there, so nothing is issued (unless `force`: a new CA)."""
    files = Files(root)
    if files.ca_cert.exists() and not files.ca_key.exists() and not force:
        return []
    issued = []
    if force or not files.ca_cert.exists():
        new_ca(files)
        force = True  # certificates of another CA would not verify any more
        issued.append("ca")
    given = {"robot": robot_addresses, "offboard": offboard_addresses}
    for side in ROUTERS:
        if force or reissue_routers or not files.cert(side).exists():
            addresses = given[side]
            if addresses is None:
                kept = files.cert(side).exists() and not force
                addresses = (
                    [a for a in router_addresses(root, side) if a not in LOCAL] if kept else []
                )
                if side == "robot" and not addresses:
                    addresses = [DEFAULT_ROBOT_ADDRESS]
            issue(files, side, addresses, server=True)
            issued.append(side)
    for user in all_users():
        if force or not files.cert(user).exists():
            issue(files, user)
            issued.append(user)
    return issued


def rotate(root: Path, name: str) -> None:
    """A new key and certificate for one user or router (a router keeps its addresses)."""
    known = [*ROUTERS, *all_users()]
    if name not in known:
        raise ConfigError(f"no user {name!r} (users: {', '.join(known)})")
    if name in ROUTERS:
        issue(Files(root), name, router_addresses(root, name), server=True)
    else:
        issue(Files(root), name)


def machine_files(root: Path, side: str) -> list[Path]:
    """What one machine needs: the CA certificate (not its key), its router's and its users'
    certificates and keys."""
    files = Files(root)
    names = [side, *side_users(side)]
    return [files.ca_cert] + [p for n in names for p in (files.cert(n), files.key(n))]
