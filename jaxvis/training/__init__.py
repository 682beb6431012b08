"""The host side of training: several seeds per process, and (later) the loops."""
