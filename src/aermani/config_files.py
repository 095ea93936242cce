"""Where the shipped Hydra configs live (package data aermani/conf; in a checkout a link to the top-level conf/), and
the check on a user's own config folder (``--config-dir``)."""

from __future__ import annotations

from pathlib import Path

CONF_DIR = Path(__file__).resolve().parent / "conf"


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
