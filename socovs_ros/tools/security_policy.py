"""Who may talk to whom: each enclave's topics and services, as DDS-Security permissions and governance.

    grants()['/socovs/visual_servo_controller'].publish   # the DDS topic names it may write

`INTERFACES` is the one table of every node's topics and services (ROS names, as the nodes create
them; `~/` is the node's own name). test_ros_security checks it against the graph of the running nodes
in camera and joint space, so it cannot drift from the code. On top of it every enclave gets what each
rclpy node creates by itself (`NODE_DEFAULTS`: /rosout, /parameter_events, answering its own
parameter and type-description services) and rmw_fastrtps's graph topic `ros_discovery_info`.

ROS names become DDS topic names as rmw_fastrtps and sros2's permissions.xsl mangle them: a topic
`rt/<name>`, a service `rq/<name>Request` (the caller writes, the server reads) and `rr/<name>Reply`
(the server writes, the caller reads). Everything else is denied (`<default>DENY</default>`): only
the controller (and the watchdog that guards it, and the calibration routine that moves the arm while
the controller is off) may write the arm's commands; only `/socovs/operator` may call `~/enable`,
`~/capture_goal` and the parameter services (`~/set_parameters` ...) of the stack's nodes.
Imports no ROS module (the keystore is made without a ROS graph).
"""
from dataclasses import dataclass
from typing import Dict, Iterable, Tuple
from xml.etree import ElementTree as ET

#: The enclave path of a node: /socovs/<node name>.
ENCLAVE_ROOT = '/socovs'
OPERATOR = 'operator'
#: The node an enclave's participant runs, where it is not the enclave's name: the operator is
#: socovs-demo's (and the tests') recorder.
ENCLAVE_NODE = {OPERATOR: 'socovs_loop_recorder'}
#: The domain ids of the governance and permissions: 0-230, all that both Fast DDS (<= 232) and Cyclone
#: DDS's security plugins (<= 230, and an <id_range> needs its <max>) take; `--domain N` narrows it.
ALL_DOMAINS = (0, 230)
JOINT_COMMANDS = 'forward_velocity_controller/commands'
TWIST_COMMANDS = 'servo_node/delta_twist_cmds'
ARM_COMMANDS = (JOINT_COMMANDS, TWIST_COMMANDS)
#: What the controller publishes its commands on: the command_watchdog's inputs (config/*.yaml:
#: joint_controller visual_servo_controller, twist_topic visual_servo_controller/twist); only the
#: watchdog (and the calibration routine) writes the arm's command topics.
CONTROLLER_COMMANDS = ('visual_servo_controller/commands', 'visual_servo_controller/twist')
PARAMETER_SERVICES = ('~/describe_parameters', '~/get_parameter_types', '~/get_parameters',
                      '~/list_parameters', '~/set_parameters', '~/set_parameters_atomically')
#: rmw_fastrtps's ROS-graph topic (a DDS name, not mangled), which sros2 allows to every enclave.
DISCOVERY_TOPIC = 'ros_discovery_info'
SCHEMA = 'http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_{}.xsd'


@dataclass(frozen=True)
class Interfaces:
    """A node's ROS endpoints: topics it publishes / subscribes, services it answers / calls."""

    publishes: Tuple[str, ...] = ()
    subscribes: Tuple[str, ...] = ()
    serves: Tuple[str, ...] = ()
    calls: Tuple[str, ...] = ()

    def __add__(self, other: 'Interfaces') -> 'Interfaces':
        return Interfaces(*(a + b for a, b in zip(self._fields(), other._fields())))

    def _fields(self):
        return self.publishes, self.subscribes, self.serves, self.calls


#: What every rclpy node creates by itself (Jazzy): its log and parameter-event publishers, and the
#: services that answer its parameters and its type descriptions.
NODE_DEFAULTS = Interfaces(publishes=('/rosout', '/parameter_events'),
                           serves=PARAMETER_SERVICES + ('~/get_type_description',))
CONTROLLER_STATUS = ('visual_servo_controller/status',)
TRACKER_OUTPUT = ('feature_tracker/features', 'feature_tracker/target_pose', 'feature_tracker/status')
CAMERA = ('camera/image_raw', 'camera/camera_info')

#: node name -> its own endpoints (camera and joint space together), as the node's code creates them.
INTERFACES: Dict[str, Interfaces] = {
    'mock_camera_robot': Interfaces(
        publishes=CAMERA + ('~/camera_pose', 'joint_states'),
        subscribes=ARM_COMMANDS + ('robot_description',)),
    'feature_tracker': Interfaces(
        publishes=('~/features', '~/target_pose', '~/status', '/diagnostics'),
        subscribes=CAMERA),
    'visual_servo_controller': Interfaces(
        publishes=CONTROLLER_COMMANDS + ('~/status', '/diagnostics'),
        subscribes=('camera/camera_info', 'joint_states', 'robot_description') + TRACKER_OUTPUT,
        serves=('~/enable', '~/capture_goal')),
    'command_watchdog': Interfaces(
        publishes=ARM_COMMANDS + ('~/status', '/diagnostics'),
        subscribes=CONTROLLER_COMMANDS + CONTROLLER_STATUS + ('robot_description',)),
    # socovs-calibrate hand-eye, online: moves the arm through its stations (the controller disabled)
    # and records the joint states and the tracker's target pose.
    'calibration': Interfaces(
        publishes=ARM_COMMANDS,
        subscribes=('joint_states', 'robot_description', 'camera/camera_info') + TRACKER_OUTPUT),
}
STACK = tuple(INTERFACES)
_OPERATED = ('mock_camera_robot', 'feature_tracker', 'visual_servo_controller', 'command_watchdog')


def _operator() -> Interfaces:
    """The operator (socovs-demo's recorder, `ros2 service call`, `ros2 param set`): reads every topic
    of the stack, calls the controller's services and every stack node's parameter services."""
    read = sorted({t for name in STACK for t in qualified(name, INTERFACES[name].publishes)})
    services = [f'visual_servo_controller/{s[2:]}' for s in INTERFACES['visual_servo_controller'].serves]
    parameters = [f'{node}/{s[2:]}' for node in _OPERATED for s in PARAMETER_SERVICES]
    return Interfaces(subscribes=tuple(read), calls=tuple(services + parameters))


def enclave_path(node: str) -> str:
    return f'{ENCLAVE_ROOT}/{node}'


def enclave_interfaces() -> Dict[str, Interfaces]:
    """enclave path -> everything its participant may create (its own endpoints plus NODE_DEFAULTS)."""
    table = {**INTERFACES, OPERATOR: _operator()}
    return {enclave_path(name): table[name] + NODE_DEFAULTS for name in table}


def qualified(node: str, names: Iterable[str]) -> Tuple[str, ...]:
    """ROS names of a node in the root namespace, fully qualified: '~/x' -> '/<node>/x', 'x' -> '/x'."""
    return tuple(f'/{node}/{n[2:]}' if n.startswith('~/') else '/' + n.lstrip('/') for n in names)


@dataclass(frozen=True)
class Grant:
    """The DDS topics one enclave may write (publish) and read (subscribe)."""

    publish: Tuple[str, ...]
    subscribe: Tuple[str, ...]


def dds_grant(node: str, interfaces: Interfaces) -> Grant:
    """The mangled DDS names: rt/ topics; a server writes rr/...Reply and reads rq/...Request, a client
    the other way round (sros2's permissions.xsl, rmw_fastrtps's prefixes)."""
    def topics(names):
        return [f'rt{n}' for n in qualified(node, names)]

    def requests(names):
        return [f'rq{n}Request' for n in qualified(node, names)]

    def replies(names):
        return [f'rr{n}Reply' for n in qualified(node, names)]
    i = interfaces
    publish = topics(i.publishes) + replies(i.serves) + requests(i.calls)
    subscribe = topics(i.subscribes) + requests(i.serves) + replies(i.calls)
    return Grant(tuple(sorted(set(publish))), tuple(sorted(set(subscribe))))


def grants() -> Dict[str, Grant]:
    """enclave path -> its Grant (`~/` names are those of the enclave's node: ENCLAVE_NODE, else the
    enclave's last path element)."""
    def node(path):
        name = path.rsplit('/', 1)[1]
        return ENCLAVE_NODE.get(name, name)
    return {path: dds_grant(node(path), interfaces) for path, interfaces in enclave_interfaces().items()}


def _domains(parent: ET.Element, domains: Tuple[int, int]) -> None:
    element = ET.SubElement(parent, 'domains')
    if domains[0] == domains[1]:
        ET.SubElement(element, 'id').text = str(domains[0])
    else:
        id_range = ET.SubElement(element, 'id_range')
        ET.SubElement(id_range, 'min').text = str(domains[0])
        ET.SubElement(id_range, 'max').text = str(domains[1])


def _dds(kind: str) -> ET.Element:
    return ET.Element('dds', {'xmlns:xsi': 'http://www.w3.org/2001/XMLSchema-instance',
                              'xsi:noNamespaceSchemaLocation': SCHEMA.format(kind)})


def _text(root: ET.Element) -> bytes:
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root) + b'\n'


def governance_xml(domains: Tuple[int, int] = ALL_DOMAINS) -> bytes:
    """sros2's default governance: unauthenticated participants refused, join access control, discovery
    and liveliness encrypted, RTPS messages signed, every topic's data and metadata encrypted and its
    reads and writes access-controlled."""
    root = _dds('governance')
    rule = ET.SubElement(ET.SubElement(root, 'domain_access_rules'), 'domain_rule')
    _domains(rule, domains)
    for tag, value in (('allow_unauthenticated_participants', 'false'),
                       ('enable_join_access_control', 'true'), ('discovery_protection_kind', 'ENCRYPT'),
                       ('liveliness_protection_kind', 'ENCRYPT'), ('rtps_protection_kind', 'SIGN')):
        ET.SubElement(rule, tag).text = value
    topic = ET.SubElement(ET.SubElement(rule, 'topic_access_rules'), 'topic_rule')
    for tag, value in (('topic_expression', '*'), ('enable_discovery_protection', 'true'),
                       ('enable_liveliness_protection', 'true'), ('enable_read_access_control', 'true'),
                       ('enable_write_access_control', 'true'), ('metadata_protection_kind', 'ENCRYPT'),
                       ('data_protection_kind', 'ENCRYPT')):
        ET.SubElement(topic, tag).text = value
    return _text(root)


def permissions_xml(enclave: str, grant: Grant, validity: Tuple[str, str],
                    domains: Tuple[int, int] = ALL_DOMAINS) -> bytes:
    """One grant for subject CN=<enclave> (the identity certificate's subject), valid over `validity`
    (ISO 8601, the certificate's): allow its topics, and the discovery topic; deny everything else."""
    root = _dds('permissions')
    element = ET.SubElement(ET.SubElement(root, 'permissions'), 'grant', {'name': enclave})
    ET.SubElement(element, 'subject_name').text = f'CN={enclave}'
    window = ET.SubElement(element, 'validity')
    for tag, when in zip(('not_before', 'not_after'), validity):
        ET.SubElement(window, tag).text = when
    for publish, subscribe in ((grant.publish, grant.subscribe), ((DISCOVERY_TOPIC,), (DISCOVERY_TOPIC,))):
        rule = ET.SubElement(element, 'allow_rule')
        _domains(rule, domains)
        for tag, names in (('publish', publish), ('subscribe', subscribe)):
            if names:
                topics = ET.SubElement(ET.SubElement(rule, tag), 'topics')
                for name in names:
                    ET.SubElement(topics, 'topic').text = name
    ET.SubElement(element, 'default').text = 'DENY'
    return _text(root)
