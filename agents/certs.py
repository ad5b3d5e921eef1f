"""A lab's certificate authority and the certificates of its hosts and agents (`cortex certs`).

Zenoh's TLS links with mutual authentication need, on every host, the lab CA's certificate
and a certificate of the host's own signed by it (its private key readable by its owner only).
``init_ca`` makes the CA (``ca.crt``, ``ca.key``) in a directory; ``issue`` signs a
certificate ``NAME.crt`` with its key ``NAME.key`` beside them, valid for both ends of a link
(server and client authentication), for the DNS names and IP addresses its peers dial it by
(``NAME`` itself always). Keys are ECDSA P-256; the ``cryptography`` package does the work.
Keep ``ca.key`` off the robots: only the machine that issues certificates needs it.
"""

from __future__ import annotations

import datetime
import ipaddress
import os
import re
from pathlib import Path

from dsr.errors import DSRError

try:
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
except ImportError:  # (the tls extra)
    _MISSING = True
else:
    _MISSING = False

__all__ = ["CA_DAYS", "LEAF_DAYS", "CertError", "init_ca", "issue"]

CA_DAYS = 3650
LEAF_DAYS = 825
_LABEL = r"[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?"
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,62}")
_HOST = re.compile(r"(?=.{1,253}$)(LABEL)(\.(LABEL))*".replace("LABEL", _LABEL))


class CertError(DSRError):
    """A certificate request that cannot be carried out (the message says why)."""


def _need_crypto() -> None:
    if _MISSING:
        raise CertError("cortex certs needs the 'cryptography' package: pip install -e '.[tls]'")


def _write(path: Path, data: bytes, mode: int) -> None:
    """Write ``data`` with ``mode`` from its creation (a key is never readable by others)."""
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(tmp, mode)
    os.replace(tmp, path)


def _days(days: int) -> datetime.timedelta:
    if type(days) is not int or days < 1:
        raise CertError(f"days must be a whole number >= 1, got {days!r}")
    return datetime.timedelta(days=days)


def init_ca(
    directory: Path | str, name: str = "CORTEX lab CA", days: int = CA_DAYS, force: bool = False
) -> tuple[Path, Path]:
    """Make the lab CA in ``directory`` (created, mode 0700): ``ca.crt`` and ``ca.key``.
    Refuses to replace an existing CA unless ``force`` (every certificate it signed would
    then stop being trusted). Returns the paths of the certificate and the key."""
    _need_crypto()
    d = Path(directory)
    crt, key = d / "ca.crt", d / "ca.key"
    if key.exists() and not force:
        raise CertError(f"{d} already holds a CA ({key}); --force replaces it")
    lifetime = _days(days)
    d.mkdir(parents=True, exist_ok=True)
    os.chmod(d, 0o700)
    k = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
    now = datetime.datetime.now(datetime.UTC)
    cert = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(subject)
        .public_key(k.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + lifetime)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                key_cert_sign=True,
                crl_sign=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(k.public_key()), critical=False)
        .sign(k, hashes.SHA256())
    )
    _write(key, _key_pem(k), 0o600)
    _write(crt, cert.public_bytes(serialization.Encoding.PEM), 0o644)
    return crt, key


def _key_pem(k: ec.EllipticCurvePrivateKey) -> bytes:
    return k.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )


def issue(
    directory: Path | str,
    name: str,
    dns: list[str] | None = None,
    ips: list[str] | None = None,
    days: int = LEAF_DAYS,
    force: bool = False,
) -> tuple[Path, Path]:
    """Sign ``NAME.crt`` (and make ``NAME.key``) with the CA in ``directory``: for a host or
    an agent called ``name``, reachable as ``name``, the ``dns`` names and the ``ips`` its
    peers dial (Zenoh checks the endpoint's host against them). Returns the two paths."""
    _need_crypto()
    d = Path(directory)
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise CertError(
            f"a certificate name is 1-63 letters, digits, '.', '_' or '-', not starting with "
            f"a punctuation mark; got {name!r}"
        )
    if name == "ca":
        raise CertError("'ca' is the CA's own certificate; name the host or agent")
    crt, key = d / f"{name}.crt", d / f"{name}.key"
    ca_crt, ca_key = d / "ca.crt", d / "ca.key"
    if not ca_key.exists() or not ca_crt.exists():
        raise CertError(f"no CA in {d}: make one with 'cortex certs init {d}'")
    if crt.exists() and not force:
        raise CertError(f"{name} already has a certificate ({crt}); --force issues a new one")
    lifetime = _days(days)
    names = [name, *(dns or [])]
    for h in names:
        if not _HOST.fullmatch(h):
            raise CertError(f"{h!r} is not a DNS name")
    addrs = []
    for a in ips or []:
        try:
            addrs.append(ipaddress.ip_address(a))
        except ValueError:
            raise CertError(f"{a!r} is not an IP address") from None
    ca = x509.load_pem_x509_certificate(ca_crt.read_bytes())
    signer = serialization.load_pem_private_key(ca_key.read_bytes(), password=None)
    if not isinstance(signer, ec.EllipticCurvePrivateKey):
        raise CertError(f"{ca_key} is not a key 'cortex certs init' makes (ECDSA)")
    k = ec.generate_private_key(ec.SECP256R1())
    now = datetime.datetime.now(datetime.UTC)
    alt: list[x509.GeneralName] = [x509.DNSName(h) for h in dict.fromkeys(names)]
    alt += [x509.IPAddress(a) for a in dict.fromkeys(addrs)]
    eku = ExtendedKeyUsageOID
    cert = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
        .issuer_name(ca.subject)
        .public_key(k.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(min(now + lifetime, ca.not_valid_after_utc))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.SubjectAlternativeName(alt), critical=False)
        .add_extension(x509.ExtendedKeyUsage([eku.SERVER_AUTH, eku.CLIENT_AUTH]), critical=False)
        .add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(signer.public_key()),
            critical=False,
        )
        .sign(signer, hashes.SHA256())
    )
    _write(key, _key_pem(k), 0o600)
    _write(crt, cert.public_bytes(serialization.Encoding.PEM), 0o644)
    return crt, key
