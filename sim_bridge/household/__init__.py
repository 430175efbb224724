"""Procedural household objects (bowls, mugs, tools, books, fruit, toys, ...) as URDF folders generated on demand.

``catalog`` names the categories and instances (``household/<category>/<NNNN>``, splits incl. 'novel');
``files`` writes an instance's folder in the cache; ``cli`` prebuilds, exports and lists them
(``python -m sim_bridge.household``). docs/household_objects.md describes the set.
"""
from __future__ import annotations

from sim_bridge.household.catalog import (CATEGORIES, GENERATOR_VERSION, HOUSEHOLD_SPLITS, NOVEL_CATEGORIES,
                                          SEEN_CATEGORIES, HouseholdObject, default_root, household_object,
                                          household_split, instance_key, instance_keys, parse_key)
from sim_bridge.household.files import BuildResult, build_object, object_files, urdf_path, write_object

__all__ = ["BuildResult", "CATEGORIES", "GENERATOR_VERSION", "HOUSEHOLD_SPLITS", "HouseholdObject", "NOVEL_CATEGORIES",
           "SEEN_CATEGORIES", "build_object", "default_root", "household_object", "household_split", "instance_key",
           "instance_keys", "object_files", "parse_key", "urdf_path", "write_object"]
