"""Every config default of adafuse, as frozen dataclasses (one file per area), and their loading.

``load_config(path, cls)`` reads a TOML or YAML file into the dataclass ``cls``; an unknown key is an error that
names the key and the keys that are allowed; nested dataclasses are nested tables.
"""

from adafuse.config.base import config_to_dict, load_config, merge_config

__all__ = ["load_config", "merge_config", "config_to_dict"]
