"""What a config names by its import path: a stage's module, a simulator adapter, a backbone builder."""

from __future__ import annotations

from vista_exp.errors import VistaError


def located(path, key: str, wanted: str, example: str, check=None):
    """The class or function at import path `path`, which config key `key` names. A path that does not import,
    or an object that fails check(obj) (it is not `wanted`), is one VistaError naming the key and an example."""
    from hydra.utils import get_object

    try:
        found = get_object(str(path))
    except Exception as err:
        raise VistaError(f"{key}={path} cannot be imported ({err})", f"name {wanted} by its import path, e.g. {key}={example}") from None
    if check is not None and not check(found):
        raise VistaError(f"{key}={path} is not {wanted}", f"name {wanted}, e.g. {key}={example}")
    return found


def subclass_of(base: type):
    """check for `located`: a class deriving from base."""
    return lambda obj: isinstance(obj, type) and issubclass(obj, base)
