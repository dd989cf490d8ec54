"""Errors raised by the derivation engine, each naming the term or identity at fault (the
classes live in :mod:`vsgen.errors`, the one taxonomy of the package)."""
from vsgen.errors import DerivationError, VerificationError

__all__ = ["DerivationError", "VerificationError"]
