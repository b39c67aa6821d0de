"""socovs-keystore: the SROS2 keystore of the stack (security_policy's enclaves, keystore's files).

    socovs-keystore create keystore                 # CA, governance, every /socovs/* enclave
    socovs-keystore create keystore --domain 7      # governance and permissions for domain 7 only
    socovs-keystore enclave keystore /socovs/feature_tracker   # a new key and certificate (rotation)
    socovs-keystore check keystore                  # every enclave complete, and a node starts with it
    socovs-keystore list                            # each enclave's DDS topics (what permissions.xml allows)

Exit 0 on success; 1 when `check` finds an enclave rmw cannot use; 2 on bad arguments (one line).
"""
import sys
import time
from pathlib import Path

from socovs_ros.tools.cli import OneLineParser
from socovs_ros.tools.security_policy import ALL_DOMAINS


def domain_id(text: str) -> int:
    value = int(text)
    if not 0 <= value <= ALL_DOMAINS[1]:
        raise ValueError(text)
    return value


def _parser() -> OneLineParser:
    parser = OneLineParser(prog='socovs-keystore', description='The SROS2 keystore of socovs_ros.')
    verbs = parser.add_subparsers(dest='verb', required=True)
    create = verbs.add_parser('create', help='a new keystore with every enclave')
    create.add_argument('keystore', type=Path)
    create.add_argument('--domain', type=domain_id, help='the one ROS_DOMAIN_ID allowed (default: 0-230)')
    create.add_argument('--days', type=int, default=3650, help='validity of the certificates')
    enclave = verbs.add_parser('enclave', help="re-issue one enclave's key, certificate and permissions")
    enclave.add_argument('keystore', type=Path)
    enclave.add_argument('enclave', help='e.g. /socovs/feature_tracker')
    enclave.add_argument('--days', type=int, default=3650)
    check = verbs.add_parser('check', help='every enclave complete, and a node starts with each enforced')
    check.add_argument('keystore', type=Path)
    check.add_argument('--enclave', action='append', help='only these (repeatable)')
    check.add_argument('--domain', type=domain_id, default=0, help='ROS_DOMAIN_ID of the test node')
    verbs.add_parser('list', help="each enclave's DDS topics, as its permissions.xml allows them")
    return parser


def main(argv=None) -> int:
    from socovs_ros.tools.keystore import (KeystoreError, check_keystore, create_enclave, create_keystore,
                                           probe)
    from socovs_ros.tools.security_policy import grants
    args = _parser().parse_args(argv)
    table = grants()
    try:
        if args.verb == 'create':
            start = time.perf_counter()
            domains = ALL_DOMAINS if args.domain is None else (args.domain, args.domain)
            made = create_keystore(args.keystore, domains, days=args.days)
            print(f'socovs-keystore: {args.keystore}: {len(made)} enclaves ({", ".join(made)}) '
                  f'in {time.perf_counter() - start:.2f} s')
        elif args.verb == 'enclave':
            if args.enclave not in table:
                raise KeystoreError(f'enclave {args.enclave}: not one of {", ".join(table)}')
            folder = create_enclave(args.keystore, args.enclave, table[args.enclave], args.days)
            print(f'socovs-keystore: re-issued {folder}')
        elif args.verb == 'check':
            return _check(args.keystore, args.enclave or list(table), args.domain, check_keystore, probe)
        else:
            for path, grant in table.items():
                print(f'{path}\n  publish:   {" ".join(grant.publish)}\n'
                      f'  subscribe: {" ".join(grant.subscribe)}')
    except (KeystoreError, OSError) as error:
        print(f'socovs-keystore: error: {error}', file=sys.stderr)
        return 2
    return 0


def _check(keystore: Path, enclaves, domain: int, check_keystore, probe) -> int:
    check_keystore(keystore, enclaves)
    failed = 0
    for enclave in enclaves:
        problem = probe(keystore, enclave, domain)
        print(f'{enclave}: {"accepted (security enforced)" if not problem else "REFUSED: " + problem}')
        failed += bool(problem)
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
