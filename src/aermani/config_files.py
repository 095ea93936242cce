"""Where the shipped Hydra configs live, and the check on a user's own config folder (``--config-dir``).

The configs are the checkout's top-level conf/, their one copy: a checkout (PYTHONPATH=src or an editable install)
reads them there, two folders above this package; a built wheel carries a copy as package data, aermani/conf/
(setup.py), read first so that an installed package never picks up a conf/ that merely sits beside it.
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent
CONF_CANDIDATES = (_PACKAGE / "conf", _PACKAGE.parents[1] / "conf")  # installed wheel, then checkout


def find_conf_dir(candidates: tuple[Path, ...] = CONF_CANDIDATES) -> Path:
    """The first folder holding the shipped configs (train.yaml); FileNotFoundError naming every place looked."""
    for folder in candidates:
        if (folder / "train.yaml").is_file():
            return folder
    raise FileNotFoundError("aermani's configs are missing: no train.yaml in " + " or ".join(map(str, candidates))
                            + "; reinstall the package (a wheel carries them) or run from a full checkout")


CONF_DIR = find_conf_dir()


def check_user_config_dir(user_dir: str | Path) -> None:
    """Hydra reads the shipped configs before a user's folder, so a user file named like a shipped one (model/mlp.yaml)
    would be ignored without a word: ValueError, one line naming the file and what to do instead."""
    user = Path(user_dir)
    if user.resolve() == CONF_DIR.resolve():
        return
    for path in sorted(user.rglob("*.yaml")):
        rel = path.relative_to(user)
        if (CONF_DIR / rel).is_file():
            raise ValueError(f"{path} has the name of a shipped config ({rel}), which is read first, so yours would "
                             f"be ignored; give it a new name (starting it with `defaults: [{rel.stem}, _self_]` "
                             f"keeps the shipped keys) and select that")
