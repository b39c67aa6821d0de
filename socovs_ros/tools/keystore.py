"""An SROS2 keystore: one CA, the governance, and an enclave per node, laid out as `ros2 security` does.

    create_keystore(Path('keystore'))         # public/ private/ enclaves/ with every socovs enclave

The layout and file names are those of sros2's `create_keystore` and `create_enclave`:

    public/ca.cert.pem         public/identity_ca.cert.pem, public/permissions_ca.cert.pem -> ca.cert.pem
    private/ca.key.pem         private/identity_ca.key.pem, private/permissions_ca.key.pem -> ca.key.pem
    enclaves/governance.xml    enclaves/governance.p7s (S/MIME, signed by the permissions CA)
    enclaves/<path>/cert.pem key.pem permissions.xml permissions.p7s
                    identity_ca.cert.pem permissions_ca.cert.pem governance.p7s  (relative symlinks)

Keys are EC P-256 (prime256v1, DDS-Security 9.3.1), PKCS#8 PEM, unencrypted (as sros2's; the private
ones are written 0600); certificates SHA-256, valid `days`, the CA's with BasicConstraints(ca, path
length 1), an enclave's with subject CN=<enclave path>. The signed files are S/MIME detached
signatures with text/plain content, what Fast DDS's PKCS7_verify and sros2 both take.
"""
import datetime
import os
import subprocess
import sys
from pathlib import Path
from typing import Dict, List, Optional, Tuple
from xml.etree import ElementTree as ET

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.hazmat.primitives.serialization import pkcs7

from socovs_ros.core.errors import ConfigError
from socovs_ros.tools.security_policy import ALL_DOMAINS, Grant, governance_xml, grants, permissions_xml

CA_NAME = 'sros2CA'          # sros2's default common name of the keystore's CA
DEFAULT_DAYS = 3650
#: What rmw (rmw_dds_common::get_security_files) requires in an enclave directory, in PEM form.
ENCLAVE_FILES = ('identity_ca.cert.pem', 'cert.pem', 'key.pem', 'permissions_ca.cert.pem',
                 'governance.p7s', 'permissions.p7s')
CA_LINKS = ('identity_ca', 'permissions_ca')


class KeystoreError(ConfigError):
    """A keystore that cannot be made or used: one line naming the file or enclave."""


def _certificate(name: str, days: int, issuer: Optional[Tuple[x509.Certificate, object]] = None):
    """(certificate, private key): a self-signed CA, or an identity signed by `issuer` (cert, key)."""
    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name([x509.NameAttribute(x509.oid.NameOID.COMMON_NAME, name)])
    now = datetime.datetime.now(datetime.timezone.utc)
    ca = issuer is None
    builder = (x509.CertificateBuilder().subject_name(subject)
               .issuer_name(subject if ca else issuer[0].subject).public_key(key.public_key())
               .serial_number(x509.random_serial_number()).not_valid_before(now)
               .not_valid_after(now + datetime.timedelta(days=days))
               .add_extension(x509.BasicConstraints(ca=ca, path_length=1 if ca else None), critical=ca))
    return builder.sign(key if ca else issuer[1], hashes.SHA256()), key


def _write(path: Path, data: bytes, private: bool = False) -> None:
    path.write_bytes(data)
    if private:
        path.chmod(0o600)


def _write_pair(cert_path: Path, key_path: Path, cert, key) -> None:
    _write(cert_path, cert.public_bytes(serialization.Encoding.PEM))
    _write(key_path, key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                       serialization.NoEncryption()), private=True)


def _link(target: Path, link: Path) -> None:
    """A symlink to `target`, relative to the link's directory (sros2's create_symlink)."""
    if link.is_symlink() or link.exists():
        link.unlink()
    link.symlink_to(os.path.relpath(target, link.parent))


def smime_sign(data: bytes, cert, key) -> bytes:
    """An S/MIME detached signature (text/plain) of `data`: a governance or permissions .p7s."""
    builder = pkcs7.PKCS7SignatureBuilder().set_data(data).add_signer(cert, key, hashes.SHA256())
    return builder.sign(serialization.Encoding.SMIME,
                        [pkcs7.PKCS7Options.Text, pkcs7.PKCS7Options.DetachedSignature])


def _load_ca(root: Path):
    cert_path, key_path = root / 'public' / 'ca.cert.pem', root / 'private' / 'ca.key.pem'
    if not cert_path.is_file() or not key_path.is_file():
        raise KeystoreError(f'{root}: not a keystore (no public/ca.cert.pem and private/ca.key.pem)')
    return (x509.load_pem_x509_certificate(cert_path.read_bytes()),
            serialization.load_pem_private_key(key_path.read_bytes(), None))


def create_keystore(root: Path, domains: Tuple[int, int] = ALL_DOMAINS, days: int = DEFAULT_DAYS,
                    enclaves: Optional[Dict[str, Grant]] = None) -> List[str]:
    """A new keystore at `root` (which must not hold one) with an enclave per entry of `enclaves`
    (default: security_policy.grants(), every socovs enclave); returns the enclave paths."""
    root = Path(root)
    if (root / 'public' / 'ca.cert.pem').exists():
        raise KeystoreError(f'{root}: a keystore exists already (rotate: make a new one elsewhere, '
                            'or re-issue one enclave with `socovs-keystore enclave`)')
    for folder in ('public', 'private', 'enclaves'):
        (root / folder).mkdir(parents=True, exist_ok=True)
    cert, key = _certificate(CA_NAME, days)
    _write_pair(root / 'public' / 'ca.cert.pem', root / 'private' / 'ca.key.pem', cert, key)
    for name in CA_LINKS:
        _link(root / 'public' / 'ca.cert.pem', root / 'public' / f'{name}.cert.pem')
        _link(root / 'private' / 'ca.key.pem', root / 'private' / f'{name}.key.pem')
    governance = governance_xml(domains)
    _write(root / 'enclaves' / 'governance.xml', governance)
    _write(root / 'enclaves' / 'governance.p7s', smime_sign(governance, cert, key))
    table = grants() if enclaves is None else enclaves
    for path, grant in table.items():
        create_enclave(root, path, grant, days)
    return list(table)


def governance_domains(root: Path) -> Tuple[int, int]:
    """The (min, max) domain ids of the keystore's governance (a single <id>: min == max)."""
    governance = ET.parse(Path(root) / 'enclaves' / 'governance.xml')
    rule = governance.find('domain_access_rules/domain_rule/domains')
    if rule.find('id') is not None:
        return (int(rule.findtext('id')),) * 2
    return int(rule.findtext('id_range/min')), int(rule.findtext('id_range/max'))


def enclave_dir(root: Path, enclave: str) -> Path:
    if not enclave.startswith('/') or any(not part for part in enclave[1:].split('/')):
        raise KeystoreError(f'enclave {enclave!r}: expected an absolute path such as /socovs/feature_tracker')
    return Path(root) / 'enclaves' / enclave.lstrip('/')


def create_enclave(root: Path, enclave: str, grant: Grant, days: int = DEFAULT_DAYS) -> Path:
    """The enclave's key and certificate (new ones: this is also how a key is rotated), its permissions
    for `grant`, signed by the keystore's CA, and the links to the CA certificates and the governance."""
    root, ca = Path(root), _load_ca(Path(root))
    folder = enclave_dir(root, enclave)
    folder.mkdir(parents=True, exist_ok=True)
    for name in CA_LINKS:
        _link(root / 'public' / f'{name}.cert.pem', folder / f'{name}.cert.pem')
    _link(root / 'enclaves' / 'governance.p7s', folder / 'governance.p7s')
    cert, key = _certificate(enclave, days, ca)
    _write_pair(folder / 'cert.pem', folder / 'key.pem', cert, key)
    validity = tuple(t.replace(tzinfo=None).isoformat(timespec='seconds')
                     for t in (cert.not_valid_before_utc, cert.not_valid_after_utc))
    permissions = permissions_xml(enclave, grant, validity, governance_domains(root))
    _write(folder / 'permissions.xml', permissions)
    _write(folder / 'permissions.p7s', smime_sign(permissions, *ca))
    return folder


def missing_files(root: Path, enclave: str) -> List[str]:
    """The files rmw needs in the enclave's directory that are not there (following the links)."""
    folder = enclave_dir(root, enclave)
    return [name for name in ENCLAVE_FILES if not (folder / name).is_file()]


def check_keystore(root: Path, enclaves) -> None:
    """KeystoreError naming the first enclave that rmw could not use."""
    if not (Path(root) / 'enclaves').is_dir():
        raise KeystoreError(f'{root}: not a keystore (make one with socovs-keystore create {root})')
    for enclave in enclaves:
        missing = missing_files(root, enclave)
        if missing:
            raise KeystoreError(f'{root}: enclave {enclave}: missing {", ".join(missing)} '
                                '(socovs-keystore create makes them)')


PROBE = ('import rclpy, sys\n'
         'rclpy.init(args=["probe", "--ros-args", "--enclave", sys.argv[1]])\n'
         'rclpy.create_node("socovs_security_probe").destroy_node()\n'
         'rclpy.shutdown()\n')


def probe(root: Path, enclave: str, domain_id: int, timeout: float = 30.0) -> str:
    """'' when rcl and the middleware start a node with `enclave` of the keystore, security enforced;
    else the middleware's last error line (e.g. a Fast DDS built without its security plugins)."""
    from socovs_ros.tools.ros_processes import ros_environment, secure_environment
    env = {**ros_environment(domain_id), **secure_environment(root)}
    try:
        done = subprocess.run([sys.executable, '-c', PROBE, enclave], env=env, capture_output=True,
                              text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return f'a node with enclave {enclave} did not start within {timeout:g} s'
    lines = [line.strip() for line in done.stderr.splitlines() if line.strip()]
    return '' if done.returncode == 0 else ' '.join(lines[-2:]).split('RCLError: ')[-1]
