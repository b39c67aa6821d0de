"""docs/parameters.md is what the schema generates (one place for every parameter)."""
from socovs_ros.core.schema import TABLES
from socovs_ros.tools import parameter_doc


def test_the_parameter_reference_is_current():
    assert parameter_doc.DOC.read_text() == parameter_doc.markdown(), \
        'docs/parameters.md is stale: run python -m socovs_ros.tools.parameter_doc'


def test_every_key_is_declared_once_with_a_description_and_a_finite_range():
    for node, specs in TABLES.items():
        names = [s.name for s in specs]
        assert len(names) == len(set(names)), node
        for s in specs:
            assert len(s.description) > 10, (node, s.name)
            if s.range is not None:
                assert s.range[0] < s.range[1] < float('inf'), (node, s.name)
