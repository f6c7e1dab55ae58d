"""A fleet's TLS certificates for Zenoh's (mutual) TLS: one CA, the router's server
certificate, one client certificate per drone (its common name is the drone's id, which
the router's ACL matches, :mod:`wire.acl`).

``logicflight certs DIR --drone d1 --drone d2 --host 192.168.1.10`` writes into DIR::

    ca.pem  ca.key                the fleet's certificate authority (keep ca.key offline)
    router.pem  router.key        the ground station's server certificate (its hosts as SANs)
    <id>.pem  <id>.key            each drone's client certificate (CN = id)

ECDSA P-256 keys, written 0600; certificates valid for ``days`` (default 365). For a real
deployment an organisation's own PKI does the same job: Zenoh only needs PEM files.
"""

from __future__ import annotations

import datetime
import ipaddress
import os
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from wire.keys import checked_name


def _write_key(path: Path, key) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                  serialization.NoEncryption()))


def _certificate(subject: str, key, issuer_name: x509.Name, issuer_key, days: int, *, ca: bool = False,
                 server_hosts: list[str] | None = None, client: bool = False) -> x509.Certificate:
    now = datetime.datetime.now(datetime.timezone.utc)
    builder = (x509.CertificateBuilder()
               .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject)]))
               .issuer_name(issuer_name).public_key(key.public_key())
               .serial_number(x509.random_serial_number())
               .not_valid_before(now - datetime.timedelta(minutes=5))
               .not_valid_after(now + datetime.timedelta(days=days))
               .add_extension(x509.BasicConstraints(ca=ca, path_length=None), critical=True))
    if ca:
        builder = builder.add_extension(x509.KeyUsage(True, False, False, False, False, True, True, False, False),
                                        critical=True)
    if server_hosts:
        names = []
        for host in server_hosts:
            try:
                names.append(x509.IPAddress(ipaddress.ip_address(host)))
            except ValueError:
                names.append(x509.DNSName(host))
        builder = builder.add_extension(x509.SubjectAlternativeName(names), critical=False)
        builder = builder.add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]), critical=False)
    if client:
        builder = builder.add_extension(x509.SubjectAlternativeName([x509.DNSName(subject)]), critical=False)
        builder = builder.add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
    return builder.sign(issuer_key, hashes.SHA256())


def _write_pair(folder: Path, name: str, cert: x509.Certificate, key) -> None:
    (folder / f"{name}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    _write_key(folder / f"{name}.key", key)


def generate_fleet_pki(folder: str | Path, drones: list[str], hosts: list[str], days: int = 365,
                       ca_name: str = "logicflight fleet CA") -> Path:
    """Write the CA, the router's certificate for ``hosts`` (IP addresses or DNS names) and
    one client certificate per drone id into ``folder`` (see the module); returns it.

    Raises:
        ValueError: no host, a drone id that is not a valid name, or ``days`` < 1.
        FileExistsError: the folder already holds a CA (``ca.key``): never overwritten.
    """
    if not hosts:
        raise ValueError("name at least one host the router is reached at (an IP address or DNS name)")
    if days < 1:
        raise ValueError(f"days must be at least 1, got {days}")
    for d in drones:
        checked_name("drone id", d)
    folder = Path(folder)
    if (folder / "ca.key").exists():
        raise FileExistsError(f"{folder / 'ca.key'} exists: a fleet's CA is never overwritten (choose another folder)")
    folder.mkdir(parents=True, exist_ok=True)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, ca_name)])
    ca = _certificate(ca_name, ca_key, ca_subject, ca_key, days, ca=True)
    _write_pair(folder, "ca", ca, ca_key)
    router_key = ec.generate_private_key(ec.SECP256R1())
    _write_pair(folder, "router", _certificate("router", router_key, ca_subject, ca_key, days,
                                               server_hosts=list(hosts)), router_key)
    for d in drones:
        key = ec.generate_private_key(ec.SECP256R1())
        _write_pair(folder, d, _certificate(d, key, ca_subject, ca_key, days, client=True), key)
    return folder
