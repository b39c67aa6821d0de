"""socovs-keystore: the SROS2 layout, the certificates and signatures (checked with OpenSSL's own
command line, the library Fast DDS verifies them with), and the least privilege of the permissions.

The layout is sros2's (sros2/keystore/_keystore.py and _enclave.py): one CA, linked as the identity and
the permissions CA, governance signed at enclaves/, per enclave a key, a certificate, permissions and
links to the CA certificates and the governance. The DDS names follow sros2's permissions.xsl.
"""
import shutil
import subprocess
from pathlib import Path
from xml.etree import ElementTree as ET

import pytest
from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec

from socovs_ros.tools import keystore_cli
from socovs_ros.tools.keystore import ENCLAVE_FILES, missing_files
from socovs_ros.tools.security_policy import Interfaces, dds_grant, enclave_path, grants, qualified

ROOT_FILES = {'public/ca.cert.pem', 'public/identity_ca.cert.pem', 'public/permissions_ca.cert.pem',
              'private/ca.key.pem', 'private/identity_ca.key.pem', 'private/permissions_ca.key.pem',
              'enclaves/governance.xml', 'enclaves/governance.p7s'}
ENCLAVE_LINKS = {'identity_ca.cert.pem': 'public/identity_ca.cert.pem',
                 'permissions_ca.cert.pem': 'public/permissions_ca.cert.pem',
                 'governance.p7s': 'enclaves/governance.p7s'}


@pytest.fixture(scope='module')
def keystore(tmp_path_factory):
    root = tmp_path_factory.mktemp('keystore') / 'ks'
    assert keystore_cli.main(['create', str(root)]) == 0
    return root


def load(path: Path):
    return x509.load_pem_x509_certificate(path.read_bytes())


def test_the_layout_is_sros2s(keystore):
    files = {str(p.relative_to(keystore)) for p in keystore.rglob('*') if not p.is_dir()}
    enclave_files = {f'enclaves{e}/{name}' for e in grants()
                     for name in ENCLAVE_FILES + ('permissions.xml',)}
    assert files == ROOT_FILES | enclave_files
    for name in ('identity_ca', 'permissions_ca'):
        assert (keystore / 'public' / f'{name}.cert.pem').readlink() == Path('ca.cert.pem')
        assert (keystore / 'private' / f'{name}.key.pem').readlink() == Path('ca.key.pem')
    for enclave in grants():
        folder = keystore / 'enclaves' / enclave.lstrip('/')
        for link, target in ENCLAVE_LINKS.items():
            assert (folder / link).is_symlink() and not (folder / link).readlink().is_absolute()
            assert (folder / link).resolve() == (keystore / target).resolve()
        assert missing_files(keystore, enclave) == []
        assert (folder / 'key.pem').stat().st_mode & 0o077 == 0


def test_every_certificate_is_p256_and_signed_by_the_ca(keystore):
    ca = load(keystore / 'public' / 'ca.cert.pem')
    assert ca.issuer == ca.subject and ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    for enclave in grants():
        cert = load(keystore / 'enclaves' / enclave.lstrip('/') / 'cert.pem')
        assert isinstance(cert.public_key().curve, ec.SECP256R1)
        assert cert.issuer == ca.subject
        assert cert.subject.rfc4514_string() == f'CN={enclave}'
        ca.public_key().verify(cert.signature, cert.tbs_certificate_bytes,
                               ec.ECDSA(cert.signature_hash_algorithm))   # raises when not


@pytest.mark.skipif(shutil.which('openssl') is None, reason='no openssl command line')
def test_openssl_verifies_the_chain_and_the_signed_documents(keystore):
    ca = str(keystore / 'public' / 'ca.cert.pem')
    signed = [(keystore / 'enclaves' / 'governance.p7s', keystore / 'enclaves' / 'governance.xml')]
    for enclave in grants():
        folder = keystore / 'enclaves' / enclave.lstrip('/')
        subprocess.run(['openssl', 'verify', '-CAfile', ca, str(folder / 'cert.pem')], check=True,
                       capture_output=True)
        signed.append((folder / 'permissions.p7s', folder / 'permissions.xml'))
    for p7s, xml in signed:
        done = subprocess.run(['openssl', 'smime', '-verify', '-text', '-in', str(p7s), '-CAfile', ca],
                              capture_output=True, check=True)
        assert done.stdout.replace(b'\r\n', b'\n') == xml.read_bytes()


def topics(keystore: Path, enclave: str, kind: str) -> set:
    root = ET.parse(keystore / 'enclaves' / enclave.lstrip('/') / 'permissions.xml').getroot()
    return {t.text for rule in root.iter(kind) for t in rule.iter('topic')}


def who(keystore: Path, kind: str, topic: str) -> set:
    """The enclaves whose signed-off permissions.xml allows `kind` (publish/subscribe) on `topic`."""
    return {e.rsplit('/', 1)[1] for e in grants() if topic in topics(keystore, e, kind)}


def test_least_privilege(keystore):
    for command in ('rt/forward_velocity_controller/commands', 'rt/servo_node/delta_twist_cmds'):
        assert who(keystore, 'publish', command) == {'command_watchdog', 'calibration'}   # not the controller
    assert who(keystore, 'publish', 'rt/visual_servo_controller/commands') == {'visual_servo_controller'}
    for service in ('enable', 'capture_goal'):
        assert who(keystore, 'publish', f'rq/visual_servo_controller/{service}Request') == {'operator'}
        assert who(keystore, 'publish', f'rr/visual_servo_controller/{service}Reply') == \
            {'visual_servo_controller'}
    for node in ('mock_camera_robot', 'feature_tracker', 'visual_servo_controller'):
        for service in ('set_parameters', 'set_parameters_atomically'):
            assert who(keystore, 'publish', f'rq/{node}/{service}Request') == {'operator'}
            assert who(keystore, 'subscribe', f'rq/{node}/{service}Request') == {node}
    assert who(keystore, 'subscribe', 'rt/camera/image_raw') == {'feature_tracker', 'operator'}
    assert who(keystore, 'publish', 'rt/camera/image_raw') == {'mock_camera_robot'}
    assert who(keystore, 'publish', 'rt/feature_tracker/features') == {'feature_tracker'}
    assert who(keystore, 'publish', 'rt/feature_tracker/target_pose') == {'feature_tracker'}
    assert who(keystore, 'publish', 'rt/joint_states') == {'mock_camera_robot'}
    assert who(keystore, 'publish', 'rt/robot_description') == set()   # robot_state_publisher's


def test_the_permissions_file_is_the_grant_and_denies_the_rest(keystore):
    for enclave, grant in grants().items():
        root = ET.parse(keystore / 'enclaves' / enclave.lstrip('/') / 'permissions.xml').getroot()
        granted = root.find('permissions/grant')
        assert granted.findtext('subject_name') == f'CN={enclave}' and granted.findtext('default') == 'DENY'
        assert topics(keystore, enclave, 'publish') == set(grant.publish) | {'ros_discovery_info'}
        assert topics(keystore, enclave, 'subscribe') == set(grant.subscribe) | {'ros_discovery_info'}
        assert root.find('permissions/grant/deny_rule') is None


def test_ros_names_are_mangled_as_sros2_and_rmw_do():
    """sros2's permissions.xsl: rt<fqn>; a service's request rq<fqn>Request, reply rr<fqn>Reply."""
    assert qualified('tracker', ('~/features', 'camera/image_raw', '/diagnostics')) == \
        ('/tracker/features', '/camera/image_raw', '/diagnostics')
    grant = dds_grant('ctl', Interfaces(publishes=('~/status',), subscribes=('feature_tracker/features',),
                                        serves=('~/enable',), calls=('other/set_parameters',)))
    assert grant.publish == ('rq/other/set_parametersRequest', 'rr/ctl/enableReply', 'rt/ctl/status')
    assert grant.subscribe == ('rq/ctl/enableRequest', 'rr/other/set_parametersReply',
                               'rt/feature_tracker/features')
    assert enclave_path('feature_tracker') == '/socovs/feature_tracker'


def test_governance_turns_authentication_encryption_and_access_control_on(keystore):
    governance = ET.parse(keystore / 'enclaves' / 'governance.xml').getroot()
    rule = governance.find('domain_access_rules/domain_rule')
    assert rule.findtext('allow_unauthenticated_participants') == 'false'
    assert rule.findtext('enable_join_access_control') == 'true'
    assert rule.findtext('discovery_protection_kind') == 'ENCRYPT'
    topic = rule.find('topic_access_rules/topic_rule')
    assert topic.findtext('topic_expression') == '*'
    for flag in ('enable_read_access_control', 'enable_write_access_control', 'enable_discovery_protection'):
        assert topic.findtext(flag) == 'true'
    assert topic.findtext('data_protection_kind') == 'ENCRYPT'
    assert topic.findtext('metadata_protection_kind') == 'ENCRYPT'


def test_cli_domain_reissue_and_errors(tmp_path, capsys):
    root = tmp_path / 'ks'
    assert keystore_cli.main(['create', str(root), '--domain', '7']) == 0
    for xml in (root / 'enclaves' / 'governance.xml',
                root / 'enclaves' / 'socovs' / 'feature_tracker' / 'permissions.xml'):
        ids = [e.text for e in ET.parse(xml).getroot().iter('id')]
        assert ids and set(ids) == {'7'}
    folder = root / 'enclaves' / 'socovs' / 'feature_tracker'
    old = load(folder / 'cert.pem')
    assert keystore_cli.main(['enclave', str(root), '/socovs/feature_tracker']) == 0
    new = load(folder / 'cert.pem')
    assert new.serial_number != old.serial_number and new.issuer == old.issuer
    capsys.readouterr()
    assert keystore_cli.main(['create', str(root)]) == 2
    assert keystore_cli.main(['enclave', str(root), '/intruder']) == 2
    assert keystore_cli.main(['enclave', str(tmp_path / 'none'), '/socovs/feature_tracker']) == 2
    errors = capsys.readouterr().err.strip().splitlines()
    assert len(errors) == 3 and all(line.startswith('socovs-keystore: error: ') for line in errors)
    assert 'exists already' in errors[0] and '/intruder' in errors[1] and 'not a keystore' in errors[2]


def test_demo_refuses_an_incomplete_keystore_in_one_line(tmp_path, capsys):
    from socovs_ros.tools import demo
    root = tmp_path / 'ks'
    assert keystore_cli.main(['create', str(root)]) == 0
    (root / 'enclaves' / 'socovs' / 'feature_tracker' / 'permissions.p7s').unlink()
    capsys.readouterr()
    assert demo.main(['--keystore', str(root), '--out', str(tmp_path / 'out'), '--no-bag']) == 2
    assert demo.main(['--keystore', str(tmp_path / 'none'), '--out', str(tmp_path / 'out'), '--no-bag']) == 2
    errors = capsys.readouterr().err.strip().splitlines()
    assert errors == [f'socovs-demo: error: {root}: enclave /socovs/feature_tracker: missing permissions.p7s '
                      '(socovs-keystore create makes them)',
                      f'socovs-demo: error: {tmp_path / "none"}: not a keystore (make one with '
                      f'socovs-keystore create {tmp_path / "none"})']
