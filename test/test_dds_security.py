"""The keystore under a real DDS-Security implementation: Cyclone DDS's builtin plugins (PKI-DH
authentication, permissions access control, AES-GCM crypto), which the PyPI rmw_fastrtps lacks.

test/dds_security/dds_security_check.c is one Cyclone participant with an enclave of the keystore (its
files as the specification's dds.sec.* properties), or without security, writing or reading one DDS
topic by its mangled name. Pairs of them show the governance and permissions enforced: the stack's own
enclaves talk; a participant without security, one whose certificate another CA signed, and enclaves
without the permission do not: their endpoint is refused, or nothing reaches the reader. Needs a C
compiler and Debian's cyclonedds-dev, cyclonedds-tools and libddsc0debian (which has the plugins).
A packet capture shows the data encrypted: the sample's text is on the wire without security, and not
between two enclaves.
"""
import os
import shutil
import socket
import subprocess
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from socovs_ros.tools.keystore import create_keystore
from socovs_ros.tools.ros_processes import private_domain_id, release_domain_id
from socovs_ros.tools.security_policy import NODE_DEFAULTS, dds_grant, enclave_path, grants

SOURCE = Path(__file__).resolve().parent / 'dds_security'
PLUGINS = Path('/usr/lib/x86_64-linux-gnu/libddsc0debian')
SECONDS = 5.0
INTRUDER = '/socovs/intruder'


def _missing() -> str:
    tools = [t for t in ('cc', 'idlc') if shutil.which(t) is None]
    cyclone = (PLUGINS / 'libdds_security_ac.so').is_file() and Path('/usr/include/dds/dds.h').is_file()
    if tools or not cyclone:
        return f'needs cc, idlc and Cyclone DDS with its security plugins (missing: {tools or PLUGINS})'
    return ''


pytestmark = pytest.mark.skipif(bool(_missing()), reason=_missing())


@pytest.fixture(scope='module')
def check(tmp_path_factory) -> Path:
    build = tmp_path_factory.mktemp('dds_check')
    subprocess.run(['idlc', '-o', str(build), str(SOURCE / 'Probe.idl')], check=True, capture_output=True)
    program = build / 'dds_security_check'
    subprocess.run(['cc', '-O1', '-o', str(program), str(SOURCE / 'dds_security_check.c'),
                    str(build / 'Probe.c'), f'-I{build}', '-lddsc'], check=True, capture_output=True)
    return program


@pytest.fixture(scope='module')
def keystores(tmp_path_factory):
    """Ours (with an authenticated enclave that may do nothing of the stack's), and a stranger's: the
    same enclave names, another CA."""
    root = tmp_path_factory.mktemp('keystores')
    create_keystore(root / 'ours', enclaves={**grants(), INTRUDER: dds_grant('intruder', NODE_DEFAULTS)})
    create_keystore(root / 'stranger')
    return root / 'ours', root / 'stranger'


def node(name: str) -> str:
    return enclave_path(name)


#: (what, writer's enclave or '-' (no security), reader's, DDS topic, expected outcome)
#: 'delivered': both endpoints created and samples arrive; 'refused writer' / 'refused reader': the
#: access control refuses that side's topic or endpoint; 'nothing': created, but no sample arrives.
CASES = [
    ('images to the tracker', node('mock_camera_robot'), node('feature_tracker'), 'rt/camera/image_raw',
     'delivered'),
    ('images to a participant without security', node('mock_camera_robot'), '-', 'rt/camera/image_raw',
     'nothing'),
    ('images to an enclave without read permission', node('mock_camera_robot'), INTRUDER,
     'rt/camera/image_raw', 'refused reader'),
    ('operator enables the controller', node('operator'), node('visual_servo_controller'),
     'rq/visual_servo_controller/enableRequest', 'delivered'),
    ('tracker enclave enables the controller', node('feature_tracker'), node('visual_servo_controller'),
     'rq/visual_servo_controller/enableRequest', 'refused writer'),
    ('no security enables the controller', '-', node('visual_servo_controller'),
     'rq/visual_servo_controller/enableRequest', 'nothing'),
    ('operator sets a parameter', node('operator'), node('visual_servo_controller'),
     'rq/visual_servo_controller/set_parametersRequest', 'delivered'),
    ('intruder enclave sets a parameter', INTRUDER, node('visual_servo_controller'),
     'rq/visual_servo_controller/set_parametersRequest', 'refused writer'),
    ('watchdog commands the arm', node('command_watchdog'), node('mock_camera_robot'),
     'rt/forward_velocity_controller/commands', 'delivered'),
    ('controller commands the arm past the watchdog', node('visual_servo_controller'),
     node('mock_camera_robot'),
     'rt/forward_velocity_controller/commands', 'refused writer'),
    ('controller commands the watchdog', node('visual_servo_controller'), node('command_watchdog'),
     'rt/visual_servo_controller/commands', 'delivered'),
    ('no security commands the arm', '-', node('mock_camera_robot'),
     'rt/forward_velocity_controller/commands', 'nothing'),
    ('tracker enclave commands the arm', node('feature_tracker'), node('mock_camera_robot'),
     'rt/servo_node/delta_twist_cmds', 'refused writer'),
    ('another CA\'s watchdog commands the arm', 'stranger:' + node('command_watchdog'),
     node('mock_camera_robot'), 'rt/forward_velocity_controller/commands', 'nothing'),
    ('mock enclave publishes features', node('mock_camera_robot'), node('visual_servo_controller'),
     'rt/feature_tracker/features', 'refused writer'),
    ('no security publishes a pose', '-', node('visual_servo_controller'), 'rt/feature_tracker/target_pose',
     'nothing'),
    ('tracker enclave publishes joint states', node('feature_tracker'), node('visual_servo_controller'),
     'rt/joint_states', 'refused writer'),
]


def participant(check: Path, keystores, enclave: str, domain: int, role: str, topic: str,
                seconds: float = SECONDS) -> str:
    ours, stranger = keystores
    root = stranger if enclave.startswith('stranger:') else ours
    done = subprocess.run([str(check), str(PLUGINS), str(root), enclave.split(':')[-1], str(domain), role,
                           topic, str(seconds)], capture_output=True, text=True, timeout=60)
    return done.stdout.strip().splitlines()[-1]


def outcome(writer: str, reader: str) -> str:
    if writer.startswith('refused'):
        return 'refused writer'
    if reader.startswith('refused'):
        return 'refused reader'
    return 'delivered' if not reader.endswith('received=0') else 'nothing'


def test_the_keystore_is_enforced_by_dds_security(check, keystores):
    """Each pair on a domain of its own (a reader sees no other case's writer)."""
    domains = [private_domain_id() for _ in CASES]
    try:
        with ThreadPoolExecutor(max_workers=2 * len(CASES)) as pool:
            runs = [(case, pool.submit(participant, check, keystores, case[1], domain, 'pub', case[3]),
                     pool.submit(participant, check, keystores, case[2], domain, 'sub', case[3]))
                    for case, domain in zip(CASES, domains)]
            results = {case[0]: (outcome(w.result(), r.result()), case[4], w.result(), r.result())
                       for case, w, r in runs}
    finally:
        for domain in domains:
            release_domain_id(domain)
    wrong = {what: result for what, result in results.items() if result[0] != result[1]}
    assert not wrong, wrong


#: The sample text of dds_security_check.c.
MARKER = b'socovs-dds-security-cleartext-marker'
WIRE_SECONDS = 2.5
TOPIC = 'rt/camera/image_raw'


def captured_while(action) -> bytes:
    """Every frame on every interface (loopback included) while `action()` runs: a raw packet socket."""
    sniffer = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.ntohs(0x0003))
    sniffer.settimeout(0.1)
    frames, done = [], threading.Event()

    def capture():
        while not done.is_set():
            try:
                frames.append(sniffer.recv(65535))
            except socket.timeout:
                pass
    thread = threading.Thread(target=capture)
    thread.start()
    try:
        result = action()
    finally:
        done.set()
        thread.join()
        sniffer.close()
    return b''.join(frames), result


@pytest.mark.skipif(os.geteuid() != 0, reason='capturing packets needs root')
def test_the_data_on_the_wire_is_encrypted(check, keystores):
    """The same sample sent without security is on the wire in clear; between two enclaves it is not,
    and still arrives."""
    def pair(writer, reader):
        domain = private_domain_id()
        try:
            with ThreadPoolExecutor(max_workers=2) as pool:
                w, r = (pool.submit(participant, check, keystores, enclave, domain, role, TOPIC,
                                    WIRE_SECONDS) for enclave, role in ((writer, 'pub'), (reader, 'sub')))
                return outcome(w.result(), r.result())
        finally:
            release_domain_id(domain)
    wire, result = captured_while(lambda: pair('-', '-'))
    assert result == 'delivered' and MARKER in wire
    wire, result = captured_while(lambda: pair(node('mock_camera_robot'), node('feature_tracker')))
    assert result == 'delivered' and MARKER not in wire and b'RTPS' in wire
