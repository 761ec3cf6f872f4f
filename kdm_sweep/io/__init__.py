"""Sweep files in (:mod:`.config`), result files out (:mod:`.result`, :mod:`.store`).

:mod:`.keys` holds the key-path validation that every table parser uses; :mod:`.result`
and :mod:`.store` need NumPy and h5py only (reading a result never imports JAX).
"""
