"""
The node graph composed: every node of a variant in one process, under one executor.

The ROS 2 component pattern for rclpy: the nodes stay separate `Node` objects with
the names, namespace, parameters and remaps that `twowheel_bringup` gives the
separate processes (each node gets exactly the `--ros-args` of `graph.ros_args` as
its own `cli_args`, so a parameter file's `/**/<node_name>` section reaches the same
node either way), and they share one process, one DDS participant and one
executor (`node_main.make_executor`). What the graph saves: one Python interpreter
and one set of DDS threads instead of one per node, and messages between the nodes
stay inside the process.

`twowheel_bringup --composed [--sim]` runs this; on exit every node's on_shutdown
runs (the drivers set 0 V), the last built first.
"""

import functools
import importlib

from twowheel_ros.ros import graph
from twowheel_ros.ros.infra.node_main import run_nodes


def node_factories(variant, params_files, namespace='', lockstep=None, scenario=None,
                   trajectory=True):
    """Return [(node name, factory)] that build the variant's nodes, in start order."""
    factories = []
    for spec in graph.nodes(variant, trajectory=trajectory):
        if not spec.node_class:
            raise ValueError(f'node {spec.name}: no node_class in the graph table')
        cls = getattr(importlib.import_module(spec.module), spec.node_class)
        cli_args = graph.ros_args(spec, params_files, namespace=namespace,
                                  lockstep=lockstep, scenario=scenario)
        factories.append((spec.name, functools.partial(
            cls, cli_args=cli_args, use_global_arguments=False)))
    return factories


def run_composed(variant, params_files, namespace='', lockstep=None, scenario=None,
                 trajectory=True, executor=None):
    """Run the variant's nodes in this process until a signal; return the exit status."""
    factories = node_factories(variant, params_files, namespace=namespace,
                               lockstep=lockstep, scenario=scenario, trajectory=trajectory)
    return run_nodes([factory for _, factory in factories], args=[], executor=executor,
                     profile_name='composed')
