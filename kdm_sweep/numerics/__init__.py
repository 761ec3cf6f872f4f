"""Numerical kernels with no domain knowledge, all LAPACK-free: small dense matrices
(:mod:`.smallmat`), extreme eigenvalues of rank-structured Hermitian parts (:mod:`.spectral`)
and polynomial root classes by Routh–Hurwitz (:mod:`.hurwitz`)."""
