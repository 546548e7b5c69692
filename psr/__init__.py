"""The predictive state representation learner (numpy and scipy only, no I/O).

The names below are the package's public interface (docs/architecture.md); they are
imported lazily so that ``import psr`` stays cheap and submodules can import each other
freely.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS: dict[str, str] = {
    "PSRError": "psr.exceptions",
    "Test": "psr.sequences",
    "EMPTY_TEST": "psr.sequences",
    "Alphabet": "psr.sequences",
    "enumerate_tests": "psr.sequences",
    "format_test": "psr.sequences",
    "parse_test": "psr.sequences",
    "OnlineLearner": "psr.learner",
    "LinearPSR": "psr.linear",
    "GradientPSR": "psr.gradient",
    "SparseGradientPSR": "psr.gradient_sparse",
    "InputOutputHMM": "psr.iohmm",
    "RefinedPSR": "psr.refined",
    "random_pomdp": "psr.random_systems",
    "NaivePredictor": "psr.naive",
    "SpectralPSR": "psr.spectral",
    "ExactPSR": "psr.exact",
    "BeliefFilter": "psr.exact",
    "linear_dimension": "psr.exact",
    "DiscoveryResult": "psr.discovery",
    "discover_core_tests": "psr.discovery",
    "dynamics_matrix_from_counts": "psr.discovery",
    "Algorithm1Controller": "psr.controller",
    "Decision": "psr.controller",
    "ExtensionRow": "psr.table2",
    "extension_table": "psr.table2",
    "POMDP": "psr.pomdp",
    "POMDPFormatError": "psr.pomdp",
    "parse_pomdp": "psr.pomdp",
    "sample_trajectory": "psr.sampling",
    "evaluate_online": "psr.evaluation",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    """Import a public name from its submodule on first use (PEP 562)."""
    module_name = _EXPORTS.get(name)
    if module_name is None:
        raise AttributeError(f"module 'psr' has no attribute {name!r}")
    return getattr(importlib.import_module(module_name), name)
