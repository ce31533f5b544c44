"""The graph runner: starts a node graph described in one YAML file (launch is not on PyPI)."""
from weed_graph.config import GraphConfig, GraphConfigError, load_graph, NodeSpec
from weed_graph.supervisor import GraphRunner

__all__ = ['GraphConfig', 'GraphConfigError', 'GraphRunner', 'NodeSpec', 'load_graph']
