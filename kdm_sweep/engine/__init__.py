"""The sweep engine: declared stages (:mod:`.stages`), a sweep's plan (:mod:`.plan`), the
one batching engine (:mod:`.batching`), running a sweep (:mod:`.sweep`), crash-safe
chunks (:mod:`.checkpoint`) and Dask scale-out (:mod:`.distributed`)."""
