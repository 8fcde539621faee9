"""
Bringup configs: where they live and how they are read (plain Python, no rclpy).

A config is a ROS 2 parameters file (``config/<name>.yaml``) with one section per node
(``ik_node``, ``driver_node``, ``gripper_node``, ``estimate_node``, ``motion_node``).  Installed to
``share/hedra_bringup/config``; when the package is not installed (tests from the source
tree) the source ``config/`` is used.  A bare file name given as the driver's
``calibration_file`` is looked up in the same directory.
"""

import os

from hedra_common import fields
from hedra_common.safe_yaml import InputError, read_yaml

NODES = ('ik_node', 'driver_node', 'gripper_node', 'estimate_node', 'motion_node')
CONFIGS = ('paper_sim', 'prototype')  # built in: config/<name>.yaml
HARDWARE = ('real', 'mock', 'sim')
EXECUTORS = ('multi', 'handover', 'events', 'single')  # HedraGraph's choices (graph.py)


class ConfigError(InputError):
    """A bringup config that cannot be used; the message names the file and the field."""

    def __init__(self, field, reason=None, source=''):
        """Take ``(field, reason[, source])``, or one whole message as the older callers do."""
        if reason is None:
            field, reason = '', field
        super().__init__(field, reason, source)


def source_config_dir():
    """Return the ``config/`` directory of the source tree."""
    return os.path.normpath(os.path.join(os.path.dirname(os.path.abspath(__file__)), '..',
                                         'config'))


def config_dir():
    """Return the installed ``share/hedra_bringup/config`` (else the source ``config/``)."""
    try:
        from ament_index_python.packages import (get_package_share_directory,
                                                 PackageNotFoundError)
    except ImportError:  # pragma: no cover - ament_index comes with rclpy
        return source_config_dir()
    try:
        path = os.path.join(get_package_share_directory('hedra_bringup'), 'config')
    except PackageNotFoundError:
        return source_config_dir()
    return path if os.path.isdir(path) else source_config_dir()


def resolve(name, directory=None):
    """
    Return the path of a config file: an existing path as is, else ``directory/name``.

    :param name: file name (``prototype_calibration.yaml``) or path
    :param directory: where to look for a bare name (default :func:`config_dir`)
    """
    if os.path.isabs(name) or os.path.exists(name):
        return os.path.abspath(name)
    return os.path.join(directory or config_dir(), name)


def config_path(config):
    """
    Return the parameters file of a config name (``paper_sim``) or a YAML path.

    :raises ConfigError: when no such file exists
    """
    if config.endswith(('.yaml', '.yml')) or os.sep in config:
        path = os.path.abspath(config)
    else:
        path = os.path.join(config_dir(), config + '.yaml')
    if not os.path.isfile(path):
        raise ConfigError(f'config {config!r}: no file {path} (built in: '
                          f'{", ".join(CONFIGS)}, or a YAML path)')
    return path


def _flatten(prefix, values, out):
    for key, value in values.items():
        name = f'{prefix}{key}'
        if isinstance(value, dict):
            _flatten(name + '.', value, out)
        else:
            out[name] = value
    return out


def load_parameters(path):
    """
    Read a parameters file into ``{node: {parameter: value}}`` (nested keys dotted).

    :raises ConfigError: when the file is not ``node: {ros__parameters: {...}}`` for every
        node of :data:`NODES`
    """
    try:
        data = read_yaml(path)
        fields.mapping(data, '(top level)', 'a mapping of node names')
        fields.check_keys(data, NODES)
        out = {}
        for node, section in data.items():
            fields.mapping(section, node, 'a mapping with ros__parameters')
            fields.check_keys(section, ('ros__parameters',), node)
            out[node] = _flatten('', fields.mapping(
                section.get('ros__parameters'), f'{node}.ros__parameters'), {})
    except InputError as exc:
        raise exc.located(path, ConfigError) from None
    missing = [n for n in NODES if n not in out]
    if missing:
        raise ConfigError(f'{path}: no section for {", ".join(missing)}')
    return out


def driver_calibration(parameters, directory=None):
    """Return the absolute calibration path named by a config's driver section."""
    name = parameters['driver_node'].get('calibration_file', '')
    if not name:
        raise ConfigError('driver_node.calibration_file: empty (name the drive train)')
    path = resolve(name, directory)
    if not os.path.isfile(path):
        raise ConfigError(f'driver_node.calibration_file: no file {path}')
    return path
