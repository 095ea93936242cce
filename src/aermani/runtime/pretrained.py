"""An artifact stored as a folder in the layout the field knows (Hugging Face's ``save_pretrained``):

    <folder>/config.json         every field of the artifact dict but the weights (runtime/artifact.py): format,
                                 model_name, model_config, spec, normalizer, meta and the digest, as sorted JSON
    <folder>/model.safetensors   the state_dict, one tensor per weight name

Reading it runs no code: JSON and safetensors hold numbers, strings and tensors only. The folder is written beside
its target and renamed onto it (atomic_files.atomic_directory), so a partial folder never replaces a good one. The
fields and the digest are those of the torch-file container (predictor.pt, Lightning checkpoints), so one artifact
has the same digest in either container.
"""

from __future__ import annotations

import json
from pathlib import Path

from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from aermani.atomic_files import atomic_directory
from aermani.errors import MissingFileError, UserError
from aermani.runtime.artifact_integrity import DIGEST_KEY, HEADER_KEYS

CONFIG_FILE = "config.json"
WEIGHTS_FILE = "model.safetensors"
CONFIG_KEYS = (*HEADER_KEYS, DIGEST_KEY)
TORCH_SUFFIXES = (".pt", ".pth", ".ckpt")


def write_pretrained(directory, d: dict) -> Path:
    """Write the artifact dict `d` (with its digest) as the folder `directory`."""
    directory = Path(directory)
    if directory.suffix in TORCH_SUFFIXES:
        raise UserError(f"{directory}: an artifact is saved as a folder ({CONFIG_FILE} + {WEIGHTS_FILE}); name it "
                        f"without the torch suffix {directory.suffix!r}")
    # allow_nan=False: strict JSON that any reader parses (the statistics and weights are checked finite on load)
    text = json.dumps({k: d[k] for k in CONFIG_KEYS}, indent=2, sort_keys=True, allow_nan=False) + "\n"
    tensors = {k: v.detach().cpu().contiguous() for k, v in d["state_dict"].items()}
    with atomic_directory(directory) as tmp:
        (tmp / CONFIG_FILE).write_text(text)
        save_file(tensors, str(tmp / WEIGHTS_FILE), metadata={"format": "pt"})
    return directory


def read_pretrained(directory) -> dict:
    """The artifact dict of the folder `directory`; refuses (UserError) a missing or unreadable file and a config
    whose keys are not CONFIG_KEYS, naming the file."""
    directory = Path(directory)
    config_path, weights_path = directory / CONFIG_FILE, directory / WEIGHTS_FILE
    for p in (config_path, weights_path):
        if not p.is_file():
            raise MissingFileError(f"{p} does not exist: an artifact folder holds {CONFIG_FILE} and {WEIGHTS_FILE} "
                                   "(as a training run's predictor/ folder)")
    try:
        config = json.loads(config_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise UserError(f"{config_path} is not JSON ({e})") from None
    if not isinstance(config, dict):
        raise UserError(f"{config_path} holds a JSON {type(config).__name__}; allowed: an object with the keys "
                        f"{list(CONFIG_KEYS)}")
    missing, unknown = [k for k in CONFIG_KEYS if k not in config], sorted(set(config) - set(CONFIG_KEYS))
    if missing or unknown:
        what = f"lacks the key(s) {missing}" if missing else f"has unknown key(s) {unknown}"
        raise UserError(f"{config_path} {what}; allowed: exactly {list(CONFIG_KEYS)}")
    try:
        state_dict = load_file(str(weights_path), device="cpu")
    except (SafetensorError, OSError, ValueError) as e:
        first = str(e).strip().splitlines()[0][:200] if str(e).strip() else type(e).__name__
        raise UserError(f"{weights_path} is not a readable safetensors file: truncated, corrupt or another format "
                        f"({first})") from None
    return {**config, "state_dict": state_dict}
