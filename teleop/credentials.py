"""A rig's credentials: a certificate authority, one certificate per role, the MAVLink key.

``fracture-teleop keys init DIR`` writes (see docs/security.md)::

    DIR/ca.pem            the rig's own certificate authority (every node trusts only it)
    DIR/ca.key            its private key (0600): keep it offline once the certificates are issued
    DIR/<role>.pem        certificate of a role, common name = the role, signed by ca.key
    DIR/<role>.key        its private key (0600)
    DIR/rig.key           32-byte MAVLink 2 signing key shared by the slave and the rig (0600)

for the roles :data:`ROLES`. Every certificate is valid for ``localhost``,
``127.0.0.1`` and the host names / addresses given with ``--hosts``, so a
node can check the name of the peer it connects to.

The zenoh access-control rules key on the certificate's common name: only
``master`` may publish commands and heartbeats and ask for the claim, only
``slave`` may publish feedback, status and events, ``observer`` may only
subscribe, ``router`` may relay (:mod:`teleop.link.security`).

Keys are EC P-256 (short handshakes; TLS 1.3 in zenoh's rustls). Nothing
is ever overwritten: ``init`` refuses a directory that already holds any of
these files.
"""

from __future__ import annotations

import datetime as dt
import ipaddress
import os
import re
from collections.abc import Sequence
from pathlib import Path

from teleop.core.errors import UserError
from teleop.protocol.credentials import ROLES, KeysDir

#: Certificates are valid this long from their creation (a rig's service interval, not forever).
DEFAULT_VALID_DAYS = 825
_HOST = re.compile(r"^(?=.{1,253}$)[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?(\.[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*$")


def parse_hosts(text: str | None) -> tuple[str, ...]:
    """``--hosts a,b,10.0.0.2`` -> names and addresses; a bad one is a :class:`UserError`."""
    hosts: list[str] = []
    for part in (text or "").split(","):
        name = part.strip()
        if not name:
            continue
        try:
            ipaddress.ip_address(name)
        except ValueError:
            if not _HOST.match(name):
                raise UserError(f"--hosts {name!r}: not a host name or IP address") from None
        hosts.append(name)
    return tuple(dict.fromkeys(hosts))


def _write_private(path: Path, data: bytes) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def _write_public(path: Path, data: bytes) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def init_keys(
    root: str | os.PathLike[str],
    hosts: Sequence[str] = (),
    *,
    valid_days: int = DEFAULT_VALID_DAYS,
    now: dt.datetime | None = None,
) -> KeysDir:
    """Create a CA, the role certificates and the rig's signing key in ``root``.

    Parameters
    ----------
    root
        Directory to write to; created (mode 0700) if missing. Must not hold
        any of the files already.
    hosts
        Extra host names / IP addresses every certificate is valid for.
    valid_days
        Validity of the certificates, days from ``now``.

    Raises
    ------
    UserError
        A file exists already (nothing is overwritten), or the directory
        cannot be written.
    """
    # cryptography is imported here: `fracture-teleop --help` must stay fast.
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    from plant.signing import KEY_BYTES

    keys = KeysDir(Path(root))
    if not 1 <= valid_days <= 36500:
        raise UserError(f"valid_days {valid_days}: expected 1 … 36500 days")
    existing = [p.name for p in keys.all_files() if p.exists()]
    if existing:
        more = f" and {len(existing) - 1} more" if len(existing) > 1 else ""
        raise UserError(f"keys init {keys.root}: {existing[0]}{more} exist already; not overwriting")
    try:
        keys.root.mkdir(mode=0o700, parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"keys init {keys.root}: {exc.strerror or exc}") from None
    start = (now or dt.datetime.now(dt.timezone.utc)) - dt.timedelta(minutes=5)  # tolerate clock skew
    end = start + dt.timedelta(days=valid_days)
    pem = serialization.Encoding.PEM
    private_format = (serialization.PrivateFormat.PKCS8, serialization.NoEncryption())

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([
        x509.NameAttribute(NameOID.ORGANIZATION_NAME, "fracture-teleop"),
        x509.NameAttribute(NameOID.COMMON_NAME, "fracture-teleop rig CA"),
    ])
    ca_ski = x509.SubjectKeyIdentifier.from_public_key(ca_key.public_key())
    ca_cert = (
        x509.CertificateBuilder()
        .subject_name(ca_name)
        .issuer_name(ca_name)
        .public_key(ca_key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(start)
        .not_valid_after(end)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=False, content_commitment=False, key_encipherment=False,
                data_encipherment=False, key_agreement=False, key_cert_sign=True, crl_sign=True,
                encipher_only=False, decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(ca_ski, critical=False)
        .sign(ca_key, hashes.SHA256())
    )
    names: list[x509.GeneralName] = [x509.DNSName("localhost"), x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]
    for host in hosts:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(host)))
        except ValueError:
            names.append(x509.DNSName(host))
    written: list[Path] = []
    try:
        _write_public(keys.ca_cert, ca_cert.public_bytes(pem))
        written.append(keys.ca_cert)
        _write_private(keys.ca_key, ca_key.private_bytes(pem, *private_format))
        written.append(keys.ca_key)
        for role in ROLES:
            key = ec.generate_private_key(ec.SECP256R1())
            cert = (
                x509.CertificateBuilder()
                .subject_name(x509.Name([
                    x509.NameAttribute(NameOID.ORGANIZATION_NAME, "fracture-teleop"),
                    x509.NameAttribute(NameOID.COMMON_NAME, role),
                ]))
                .issuer_name(ca_name)
                .public_key(key.public_key())
                .serial_number(x509.random_serial_number())
                .not_valid_before(start)
                .not_valid_after(end)
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .add_extension(x509.SubjectAlternativeName(names), critical=False)
                # every node is both a TLS server (listening) and a client (connecting)
                .add_extension(
                    x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]),
                    critical=False,
                )
                .add_extension(
                    x509.AuthorityKeyIdentifier.from_issuer_subject_key_identifier(ca_ski), critical=False
                )
                .sign(ca_key, hashes.SHA256())
            )
            _write_public(keys.cert(role), cert.public_bytes(pem))
            written.append(keys.cert(role))
            _write_private(keys.key(role), key.private_bytes(pem, *private_format))
            written.append(keys.key(role))
        _write_private(keys.rig_key, os.urandom(KEY_BYTES))
        written.append(keys.rig_key)
    except OSError as exc:
        for path in written:  # never leave half a set behind
            path.unlink(missing_ok=True)
        raise UserError(f"keys init {keys.root}: {exc.strerror or exc}") from None
    return keys


def certificate_common_name(path: str | os.PathLike[str]) -> str:
    """The common name of a PEM certificate (tests and ``keys show``)."""
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    cert = x509.load_pem_x509_certificate(Path(path).read_bytes())
    attrs = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
    value = attrs[0].value if attrs else ""
    return value if isinstance(value, str) else value.decode()
