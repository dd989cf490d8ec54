"""Errors raised by the derivation engine, each naming the term or identity at fault."""


class DerivationError(ValueError):
    """The geometry cannot be turned into the paper's linear parameterization."""


class VerificationError(RuntimeError):
    """An identity that must hold did not."""
