"""A lab's certificate authority and its certificates (`cortex certs`)."""

from __future__ import annotations

import ipaddress
import stat
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("cryptography")

from cryptography import x509
from cryptography.x509.oid import ExtendedKeyUsageOID

from agents import certs
from agents.cli import main


def _mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


def test_init_makes_a_ca_whose_key_only_its_owner_reads(tmp_path: Path) -> None:
    crt, key = certs.init_ca(tmp_path / "lab")
    ca = x509.load_pem_x509_certificate(crt.read_bytes())
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    assert ca.subject == ca.issuer
    assert _mode(key) == 0o600 and _mode(tmp_path / "lab") == 0o700
    with pytest.raises(certs.CertError, match="already holds a CA"):
        certs.init_ca(tmp_path / "lab")
    again, _ = certs.init_ca(tmp_path / "lab", force=True)
    assert x509.load_pem_x509_certificate(again.read_bytes()).serial_number != ca.serial_number


def test_issue_signs_a_certificate_for_both_ends_of_a_link(tmp_path: Path) -> None:
    certs.init_ca(tmp_path)
    crt, key = certs.issue(tmp_path, "robot", dns=["robot.lab"], ips=["192.168.1.10"])
    ca = x509.load_pem_x509_certificate((tmp_path / "ca.crt").read_bytes())
    c = x509.load_pem_x509_certificate(crt.read_bytes())
    c.verify_directly_issued_by(ca)
    san = c.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert san.get_values_for_type(x509.DNSName) == ["robot", "robot.lab"]
    assert san.get_values_for_type(x509.IPAddress) == [ipaddress.ip_address("192.168.1.10")]
    eku = c.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
    assert set(eku) == {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH}
    assert _mode(key) == 0o600
    with pytest.raises(certs.CertError, match="already has a certificate"):
        certs.issue(tmp_path, "robot")


@pytest.mark.parametrize(
    ("name", "kw", "message"),
    [
        ("robot", {"ips": ["192.168.1.300"]}, "not an IP address"),
        ("../robot", {}, "a certificate name is"),
        ("", {}, "a certificate name is"),
        ("ca", {}, "the CA's own"),
        ("robot", {"dns": ["bad host"]}, "not a DNS name"),
        ("robot", {"days": 0}, "days"),
    ],
)
def test_bad_requests_are_named(
    tmp_path: Path, name: str, kw: dict[str, Any], message: str
) -> None:
    certs.init_ca(tmp_path)
    with pytest.raises(certs.CertError, match=message):
        certs.issue(tmp_path, name, **kw)


def test_issue_without_a_ca_says_how_to_make_one(tmp_path: Path) -> None:
    with pytest.raises(certs.CertError, match="cortex certs init"):
        certs.issue(tmp_path, "robot")


def test_the_cli_makes_and_issues(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d = str(tmp_path / "lab")
    assert main(["certs", "init", d]) == 0
    assert main(["certs", "issue", d, "viewer", "--ip", "127.0.0.1"]) == 0
    out = capsys.readouterr().out
    assert "ca.crt" in out and "viewer.crt" in out and "viewer.key" in out
    assert main(["certs", "issue", d, "viewer"]) == 2
    assert "already has a certificate" in capsys.readouterr().err
