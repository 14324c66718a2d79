"""Hydra's search path gets the config group files of every coevolve plugin installed.

A plugin package names the package holding its config groups (say `robot/hexapod.yaml`) under the
entry-point group `coevolve.conf`; Hydra finds this plugin in the `hydra_plugins` namespace, for
`coevolve` and `python -m coevolve` as for the compose API, so `--help` lists the plugin's options
and `--cfg job` composes them like coevolve's own.
"""

from __future__ import annotations

from hydra.core.config_search_path import ConfigSearchPath
from hydra.plugins.search_path_plugin import SearchPathPlugin


class CoevolvePluginConfigs(SearchPathPlugin):
    def manipulate_search_path(self, search_path: ConfigSearchPath) -> None:
        from coevolve.registry import config_packages

        for package in config_packages():
            search_path.append(provider=f"coevolve plugin {package}", path=f"pkg://{package}")
