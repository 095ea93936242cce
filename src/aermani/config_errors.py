"""Hydra's own refusals, before a job starts, as the one line every other refusal is.

Hydra reports an unknown config option, a typo'd key, a bad override or an unwritable run folder in several lines
(an option list, a hint, a search path). ``one_line`` turns each into a line that names the bad value and what is
allowed; ``AERMANI_DEBUG=1`` keeps Hydra's exception and its traceback.
"""

from __future__ import annotations

import errno
import sys

from hydra.errors import ConfigCompositionException, HydraException, MissingConfigException, OverrideParseException
from omegaconf.errors import ConfigAttributeError, ConfigKeyError, OmegaConfBaseException

from aermani.config_files import CONF_DIR


def one_line(e: BaseException, config_name: str) -> str | None:
    """The line for an exception Hydra raised before the job ran; None for one that is not Hydra's to report."""
    if isinstance(e, MissingConfigException):
        return _missing_option(e)
    if isinstance(e, ConfigCompositionException) and isinstance(e.__cause__, (ConfigKeyError, ConfigAttributeError)):
        return _unknown_key(e.__cause__, config_name)
    if isinstance(e, OverrideParseException):
        return f"cannot parse the override {e.override!r} ({_lines(e)[0]}); overrides are key=value, group=option"
    if isinstance(e, (HydraException, OmegaConfBaseException)):
        cause = e.__cause__ if isinstance(e.__cause__, OmegaConfBaseException) else None
        return "; ".join(_lines(e) + (_lines(cause)[:1] if cause else []))
    if isinstance(e, OSError) and e.filename and e.errno in (errno.ENOSPC, errno.EDQUOT):
        return f"{e.filename}: disk full ({e.strerror}) while Hydra set up the run folder; free some space and rerun"
    if isinstance(e, OSError) and e.filename:
        return (f"cannot create {e.filename} ({e.strerror}): the run folder (hydra.run.dir, under $AERMANI_ROOT "
                "or the working directory) must be writable; choose another hydra.run.dir")
    return None


def _lines(e: BaseException) -> list[str]:
    skip = ("See https://hydra.cc", "Config search path", "\tprovider=", "provider=")
    return [ln.strip() for ln in str(e).splitlines() if ln.strip() and not ln.strip().startswith(skip)]


def _missing_option(e: MissingConfigException) -> str:
    group, _, name = (e.missing_cfg_file or "").rpartition("/")
    options = sorted(o for o in e.options or () if not o.startswith("_"))  # _schema, _module: bases, not options
    if group and options:
        return f"{group}={name}: no such option; allowed: {', '.join(options)}"
    return "; ".join(_lines(e)[:2])


def _unknown_key(cause: OmegaConfBaseException, config_name: str) -> str:
    key = cause.full_key or "?"
    parent = key.rpartition(".")[0]
    value = next((a.split("=", 1)[1] for a in sys.argv[1:] if a.split("=", 1)[0] == key), "...")
    allowed = _keys_at(parent, config_name, [a for a in sys.argv[1:] if a.split("=", 1)[0] != key])
    where = f"under {parent}" if parent else "at the top level"
    listed = f"; allowed {where}: {', '.join(allowed)}" if allowed else ""
    return f"{key}: no such key{listed} (a new key is added with +{key}={value})"


def _keys_at(parent: str, config_name: str, overrides: list[str]) -> list[str]:
    """The keys of the config node `parent`, composed with the other overrides; [] when that fails too."""
    try:
        from hydra import compose, initialize_config_dir
        from omegaconf import OmegaConf

        overrides = [a for a in overrides if "=" in a and not a.startswith("-") and not a.startswith("hydra.")]
        with initialize_config_dir(str(CONF_DIR), version_base="1.3"):
            cfg = compose(config_name, overrides=overrides)
        node = OmegaConf.select(cfg, parent) if parent else cfg
        return [str(k) for k in node.keys()] if hasattr(node, "keys") else []
    except Exception:  # the list is a courtesy: the line names the bad key either way
        return []
