"""The documents that are made from the code are current."""
from __future__ import annotations

import importlib.util

from ros_harness import ROOT


def test_the_parameters_document_is_made_from_the_specs():
    loader = importlib.util.spec_from_file_location('parameters_doc', ROOT / 'scripts' / 'parameters_doc.py')
    assert loader is not None and loader.loader is not None
    module = importlib.util.module_from_spec(loader)
    loader.loader.exec_module(module)
    text = module.document()
    assert (ROOT / 'docs' / 'parameters.md').read_text() == text, 'run python scripts/parameters_doc.py'
    assert '`laser_max_range`' in text and '`footprint_radius`' in text and '`lethal_threshold`' in text
