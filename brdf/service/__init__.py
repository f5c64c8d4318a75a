"""The HTTP service answering eval / sample / pdf batches.

Importing it makes idle thread pools sleep rather than spin (:mod:`brdf.service.tuning`),
as a server sharing its cores needs; this happens before numpy loads when the service is
started as ``brdf serve``.
"""

from .tuning import quiet_idle_threads

quiet_idle_threads()
