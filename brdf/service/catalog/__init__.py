"""The material catalog of the service, by concern:

* :mod:`.entries`: one material's record, catalog files, checks on ids and specs;
* :mod:`.store`: materials created over the API, shared by the workers through a folder;
* :mod:`.cache`: built materials in memory under the ``BRDF_CACHE_MB`` budget;
* :mod:`.scenes`: preparing the materials a render names;
* :mod:`.materials`: :class:`Catalog`, the lookup and writes the routers use.
"""

from .cache import MemoryCache, estimate_nbytes
from .entries import (DESCRIPTION_MAX_LENGTH, ID_MAX_LENGTH, ID_PATTERN, CatalogFileError, Conflict, Entry,
                      MaterialExists, MaterialNotFound, MaterialReadOnly, builtin_entries, check_description, check_id,
                      check_request_spec, parse_entries, read_document, spec_channels)
from .materials import Catalog, table_shape
from .scenes import prepare_scene, with_wavelengths
from .store import SharedStore

__all__ = ["DESCRIPTION_MAX_LENGTH", "ID_MAX_LENGTH", "ID_PATTERN", "Catalog", "CatalogFileError", "Conflict",
           "Entry", "MaterialExists", "MaterialNotFound", "MaterialReadOnly", "MemoryCache", "SharedStore",
           "builtin_entries", "check_description", "check_id", "check_request_spec", "estimate_nbytes",
           "parse_entries", "prepare_scene", "read_document", "spec_channels", "table_shape", "with_wavelengths"]
