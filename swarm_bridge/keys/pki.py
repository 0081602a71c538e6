"""X.509 material for a swarm's mutual-TLS Zenoh network, written with ``cryptography``.

One self-signed CA signs a router (server) certificate with SAN entries (DNS names and
IP addresses, as rustls requires for ``tls/HOST:PORT``) and one client certificate per
identity, whose subject common name (``agent-<sysid>``, ``operator-<k>``) is what the
router's ``access_control`` subjects match (``cert_common_names``). Keys are EC P-256;
certificates and keys are PEM files, private keys mode 0600.
"""

from __future__ import annotations

import datetime
import ipaddress
import os
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

VALIDITY_DAYS = 825
"""Days a certificate stays valid (the CA too)."""
_BACKDATE = datetime.timedelta(minutes=5)  # tolerate a little clock skew between hosts


@dataclass(frozen=True)
class Pem:
    """The PEM files of one certificate: ``cert`` and its private ``key``."""

    cert: Path
    key: Path


def _new_key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def _write_key(path: Path, key: ec.EllipticCurvePrivateKey) -> None:
    data = key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def _write_cert(path: Path, cert: x509.Certificate) -> None:
    path.write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def _name(common_name: str, organisation: str) -> x509.Name:
    return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, organisation),
                      x509.NameAttribute(NameOID.COMMON_NAME, common_name)])


def _builder(subject: x509.Name, issuer: x509.Name,
             public_key: ec.EllipticCurvePublicKey) -> x509.CertificateBuilder:
    now = datetime.datetime.now(datetime.UTC)
    return (x509.CertificateBuilder().subject_name(subject).issuer_name(issuer)
            .public_key(public_key).serial_number(x509.random_serial_number())
            .not_valid_before(now - _BACKDATE)
            .not_valid_after(now + datetime.timedelta(days=VALIDITY_DAYS)))


class CertificateAuthority:
    """A CA that signs the swarm's certificates; :meth:`create` makes and writes one."""

    def __init__(self, key: ec.EllipticCurvePrivateKey, cert: x509.Certificate,
                 pem: Pem) -> None:
        self._key = key
        self.cert = cert
        self.pem = pem

    @classmethod
    def create(cls, directory: Path, organisation: str) -> CertificateAuthority:
        """A new CA ``<organisation> CA`` written to ``directory/ca.pem`` and ``ca.key``."""
        key = _new_key()
        name = _name(f"{organisation} CA", organisation)
        cert = (_builder(name, name, key.public_key())
                .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
                .add_extension(x509.KeyUsage(
                    digital_signature=True, key_cert_sign=True, crl_sign=True,
                    content_commitment=False, key_encipherment=False, data_encipherment=False,
                    key_agreement=False, encipher_only=False, decipher_only=False),
                    critical=True)
                .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()),
                               critical=False)
                .sign(key, hashes.SHA256()))
        pem = Pem(directory / "ca.pem", directory / "ca.key")
        _write_cert(pem.cert, cert)
        _write_key(pem.key, key)
        return cls(key, cert, pem)

    def issue(self, directory: Path, common_name: str, *, server_names: tuple[str, ...] = (),
              client: bool = True) -> Pem:
        """Sign a certificate for ``common_name``, written to ``directory/<cn>.pem`` / ``.key``.

        ``server_names`` (DNS names or IP addresses) make it a server certificate too, with
        each name as a SAN entry (``IPAddress`` for an address, ``DNSName`` otherwise).
        """
        key = _new_key()
        usages = []
        if client:
            usages.append(ExtendedKeyUsageOID.CLIENT_AUTH)
        builder = _builder(_name(common_name, self._organisation), self.cert.subject,
                           key.public_key())
        if server_names:
            usages.append(ExtendedKeyUsageOID.SERVER_AUTH)
            builder = builder.add_extension(
                x509.SubjectAlternativeName([_san(n) for n in server_names]), critical=False)
        cert = (builder
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
                .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(
                    self._key.public_key()), critical=False)
                .sign(self._key, hashes.SHA256()))
        pem = Pem(directory / f"{common_name}.pem", directory / f"{common_name}.key")
        _write_cert(pem.cert, cert)
        _write_key(pem.key, key)
        return pem

    @property
    def _organisation(self) -> str:
        return str(self.cert.subject.get_attributes_for_oid(NameOID.ORGANIZATION_NAME)[0].value)


def _san(name: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(name))
    except ValueError:
        return x509.DNSName(name)


def common_name(cert_path: Path) -> str:
    """The subject common name of the PEM certificate at ``cert_path``."""
    cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
    return str(cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value)
