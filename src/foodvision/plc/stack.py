"""The protocol stacks of the PLC link, imported on use (the ``plc`` extra)."""

from __future__ import annotations

__all__ = ["require_stack"]


def require_stack(protocol: str) -> None:
    """Import the protocol stack of ``protocol`` (``"opcua"``, ``"modbus"``).

    Raise an ``ImportError`` naming the extra if it is not installed.
    """
    import importlib

    mod = "asyncua" if protocol == "opcua" else "pymodbus"
    try:
        importlib.import_module(mod)
    except ImportError as exc:
        raise ImportError(f"the {protocol} link needs the package {mod}, not installed ({exc}): "
                          "install it with  pip install 'foodvision[plc]'") from exc
