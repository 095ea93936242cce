"""The NanoBench splits (``data.split``), fixed by flight before any model was trained; never by row.

Each split lists flights by key ``<controller>/<name>`` (data/nanobench.py names them): ``train`` (the flights whose
windows train a model, ``validation`` held out of them), ``validation`` (training flights held out whole: model
selection, the learning-rate search and the budget rule read only these) and ``test`` (scored open loop, Table I).

- path:       unseen path family. Train the five PID families of flights/ (circle B2, figure-eight B3, helix B5,
              linear ramp B6, oval B7); test the PID trefoils (B9).
- speed:      unseen speed. Train the slow and medium PID flights, test the fast ones. The linear ramps (two
              speeds in one flight) are in neither; B5_helix_rep1 is slow (its metadata: 0.5 m/s, helix slow's).
- controller: unseen controller. Train every PID flight, test the Mellinger trefoils.
- battery:    unseen battery level. Over the PID flights ranked by their airborne mean voltage, test the lowest
              quarter and train the upper half; the quarter between is left out, so that every test voltage lies
              below every training voltage by a margin (docs/decisions.md gives the voltages and the reason).

Validation flights: every fifth training flight in key order, starting with the third (``VALIDATION_EVERY``,
``VALIDATION_FIRST``), so each split holds out about a fifth of its training flights, spread over families and
speeds. ``derive`` applies these rules to the flight infos of a copy of the release;
``python experiments/nanobench_splits.py <release folder>`` prints the tables below from it, which is how they were
written (the voltages come from the logs alone, before any model was trained).
"""

from __future__ import annotations

NAMES = ("path", "speed", "controller", "battery")
VALIDATION_EVERY = 5
VALIDATION_FIRST = 2
PATH_TRAIN_FAMILIES = ("circle", "figure8", "helix", "linear_ramp", "oval")
TEST_FAMILY = "trefoil"
SPEED_OF = {"B5_helix_rep1": "slow"}  # flights whose name carries no speed: their metadata's speed_mps


def _speed(info: dict) -> str | None:
    return SPEED_OF.get(info["name"], info.get("speed"))


def derive(infos: list[dict]) -> dict:
    """{split: {"train", "validation", "test"}} from the infos of flights that fly (keys, controller, family,
    speed, vbat_mean), by the rules of the module docstring."""
    pid = [i for i in infos if i["controller"] == "pid"]
    ranked = sorted(pid, key=lambda i: i["vbat_mean"])
    quarter, half = len(ranked) // 4, len(ranked) // 2
    raw = {
        "path": ([i for i in pid if i["family"] in PATH_TRAIN_FAMILIES],
                 [i for i in pid if i["family"] == TEST_FAMILY]),
        "speed": ([i for i in pid if _speed(i) in ("slow", "medium")], [i for i in pid if _speed(i) == "fast"]),
        "controller": (pid, [i for i in infos if i["controller"] == "mellinger"]),
        "battery": (ranked[len(ranked) - half:], ranked[:quarter]),
    }
    out = {}
    for name, (train, test) in raw.items():
        train = sorted(i["key"] for i in train)
        out[name] = {"train": tuple(train), "validation": tuple(train[VALIDATION_FIRST::VALIDATION_EVERY]),
                     "test": tuple(sorted(i["key"] for i in test))}
    return out


def check(split: str) -> dict:
    """The split's flight lists, or one ValueError naming the split and the ones that exist."""
    if split not in SPLITS:
        raise ValueError(f"data.split={split!r}; allowed: {', '.join(NAMES)}")
    return SPLITS[split]


def render(splits: dict, infos: list[dict]) -> str:
    """The tables below as Python literals: the PID flights' voltages, then the splits."""
    lines = ["VBAT_MEAN = {"]
    lines += [f"    {i['key']!r}: {i['vbat_mean']:.4f}," for i in sorted(infos, key=lambda i: i["key"])
              if i["controller"] == "pid"]
    lines += ["}", "", "SPLITS = {"]
    for name, parts in splits.items():
        lines.append(f"    {name!r}: {{")
        for part, keys in parts.items():
            lines.append(f"        {part!r}: (")
            lines += [f"            {k!r}," for k in keys]
            lines.append("        ),")
        lines.append("    },")
    return "\n".join(lines + ["}"])


# fmt: off
# Airborne mean battery voltage [V] of each PID flight (data/nanobench.py's rows kept), as survey() read it: the
# battery split's only input.
VBAT_MEAN = {
    'pid/B2_circle_fast_rep1': 3.4330,
    'pid/B2_circle_fast_rep2': 3.1042,
    'pid/B2_circle_fast_rep3': 3.4181,
    'pid/B2_circle_medium_rep1': 3.4289,
    'pid/B2_circle_medium_rep2': 3.2926,
    'pid/B2_circle_medium_rep3': 3.1406,
    'pid/B2_circle_slow_rep1': 3.4004,
    'pid/B2_circle_slow_rep2': 3.5171,
    'pid/B2_circle_slow_rep3': 3.3840,
    'pid/B3_figure8_fast_rep1': 3.5355,
    'pid/B3_figure8_fast_rep2': 3.2932,
    'pid/B3_figure8_medium_rep1': 3.4543,
    'pid/B3_figure8_medium_rep2': 3.0974,
    'pid/B3_figure8_slow_rep1': 3.4526,
    'pid/B3_figure8_slow_rep2': 3.4791,
    'pid/B3_figure8_slow_rep3': 3.5092,
    'pid/B5_helix_fast_rep1': 3.4488,
    'pid/B5_helix_fast_rep2': 3.3528,
    'pid/B5_helix_fast_rep3': 3.3352,
    'pid/B5_helix_medium_rep1': 3.2920,
    'pid/B5_helix_medium_rep2': 3.5787,
    'pid/B5_helix_medium_rep3': 3.5164,
    'pid/B5_helix_rep1': 3.5320,
    'pid/B5_helix_slow_rep1': 3.4735,
    'pid/B5_helix_slow_rep2': 3.3095,
    'pid/B6_linear_ramp_rep2': 3.2392,
    'pid/B6_linear_ramp_rep3': 3.3098,
    'pid/B6_linear_ramp_rep4': 3.2978,
    'pid/B7_oval_fast_rep1': 3.3197,
    'pid/B7_oval_fast_rep2': 3.4527,
    'pid/B7_oval_fast_rep3': 3.3668,
    'pid/B7_oval_medium_rep1': 3.4548,
    'pid/B7_oval_medium_rep2': 3.6535,
    'pid/B7_oval_medium_rep3': 3.5657,
    'pid/B7_oval_slow_rep2': 3.4455,
    'pid/B7_oval_slow_rep3': 3.2975,
    'pid/B9_trefoil_fast_rep1': 3.6131,
    'pid/B9_trefoil_fast_rep2': 3.3095,
    'pid/B9_trefoil_medium_rep1': 3.6243,
    'pid/B9_trefoil_medium_rep2': 3.1671,
    'pid/B9_trefoil_medium_rep3': 3.6101,
    'pid/B9_trefoil_medium_rep4': 3.6581,
    'pid/B9_trefoil_slow_rep1': 3.6057,
    'pid/B9_trefoil_slow_rep2': 3.5617,
    'pid/B9_trefoil_slow_rep3': 3.6978,
    'pid/B9_trefoil_slow_rep4': 3.6062,
    'pid/B9_trefoil_slow_rep5': 3.5818,
    'pid/B9_trefoil_slow_rep6': 3.3532,
}

SPLITS = {
    'path': {
        'train': (
            'pid/B2_circle_fast_rep1',
            'pid/B2_circle_fast_rep2',
            'pid/B2_circle_fast_rep3',
            'pid/B2_circle_medium_rep1',
            'pid/B2_circle_medium_rep2',
            'pid/B2_circle_medium_rep3',
            'pid/B2_circle_slow_rep1',
            'pid/B2_circle_slow_rep2',
            'pid/B2_circle_slow_rep3',
            'pid/B3_figure8_fast_rep1',
            'pid/B3_figure8_fast_rep2',
            'pid/B3_figure8_medium_rep1',
            'pid/B3_figure8_medium_rep2',
            'pid/B3_figure8_slow_rep1',
            'pid/B3_figure8_slow_rep2',
            'pid/B3_figure8_slow_rep3',
            'pid/B5_helix_fast_rep1',
            'pid/B5_helix_fast_rep2',
            'pid/B5_helix_fast_rep3',
            'pid/B5_helix_medium_rep1',
            'pid/B5_helix_medium_rep2',
            'pid/B5_helix_medium_rep3',
            'pid/B5_helix_rep1',
            'pid/B5_helix_slow_rep1',
            'pid/B5_helix_slow_rep2',
            'pid/B6_linear_ramp_rep2',
            'pid/B6_linear_ramp_rep3',
            'pid/B6_linear_ramp_rep4',
            'pid/B7_oval_fast_rep1',
            'pid/B7_oval_fast_rep2',
            'pid/B7_oval_fast_rep3',
            'pid/B7_oval_medium_rep1',
            'pid/B7_oval_medium_rep2',
            'pid/B7_oval_medium_rep3',
            'pid/B7_oval_slow_rep2',
            'pid/B7_oval_slow_rep3',
        ),
        'validation': (
            'pid/B2_circle_fast_rep3',
            'pid/B2_circle_slow_rep2',
            'pid/B3_figure8_medium_rep2',
            'pid/B5_helix_fast_rep2',
            'pid/B5_helix_rep1',
            'pid/B6_linear_ramp_rep4',
            'pid/B7_oval_medium_rep2',
        ),
        'test': (
            'pid/B9_trefoil_fast_rep1',
            'pid/B9_trefoil_fast_rep2',
            'pid/B9_trefoil_medium_rep1',
            'pid/B9_trefoil_medium_rep2',
            'pid/B9_trefoil_medium_rep3',
            'pid/B9_trefoil_medium_rep4',
            'pid/B9_trefoil_slow_rep1',
            'pid/B9_trefoil_slow_rep2',
            'pid/B9_trefoil_slow_rep3',
            'pid/B9_trefoil_slow_rep4',
            'pid/B9_trefoil_slow_rep5',
            'pid/B9_trefoil_slow_rep6',
        ),
    },
    'speed': {
        'train': (
            'pid/B2_circle_medium_rep1',
            'pid/B2_circle_medium_rep2',
            'pid/B2_circle_medium_rep3',
            'pid/B2_circle_slow_rep1',
            'pid/B2_circle_slow_rep2',
            'pid/B2_circle_slow_rep3',
            'pid/B3_figure8_medium_rep1',
            'pid/B3_figure8_medium_rep2',
            'pid/B3_figure8_slow_rep1',
            'pid/B3_figure8_slow_rep2',
            'pid/B3_figure8_slow_rep3',
            'pid/B5_helix_medium_rep1',
            'pid/B5_helix_medium_rep2',
            'pid/B5_helix_medium_rep3',
            'pid/B5_helix_rep1',
            'pid/B5_helix_slow_rep1',
            'pid/B5_helix_slow_rep2',
            'pid/B7_oval_medium_rep1',
            'pid/B7_oval_medium_rep2',
            'pid/B7_oval_medium_rep3',
            'pid/B7_oval_slow_rep2',
            'pid/B7_oval_slow_rep3',
            'pid/B9_trefoil_medium_rep1',
            'pid/B9_trefoil_medium_rep2',
            'pid/B9_trefoil_medium_rep3',
            'pid/B9_trefoil_medium_rep4',
            'pid/B9_trefoil_slow_rep1',
            'pid/B9_trefoil_slow_rep2',
            'pid/B9_trefoil_slow_rep3',
            'pid/B9_trefoil_slow_rep4',
            'pid/B9_trefoil_slow_rep5',
            'pid/B9_trefoil_slow_rep6',
        ),
        'validation': (
            'pid/B2_circle_medium_rep3',
            'pid/B3_figure8_medium_rep2',
            'pid/B5_helix_medium_rep2',
            'pid/B7_oval_medium_rep1',
            'pid/B9_trefoil_medium_rep1',
            'pid/B9_trefoil_slow_rep2',
        ),
        'test': (
            'pid/B2_circle_fast_rep1',
            'pid/B2_circle_fast_rep2',
            'pid/B2_circle_fast_rep3',
            'pid/B3_figure8_fast_rep1',
            'pid/B3_figure8_fast_rep2',
            'pid/B5_helix_fast_rep1',
            'pid/B5_helix_fast_rep2',
            'pid/B5_helix_fast_rep3',
            'pid/B7_oval_fast_rep1',
            'pid/B7_oval_fast_rep2',
            'pid/B7_oval_fast_rep3',
            'pid/B9_trefoil_fast_rep1',
            'pid/B9_trefoil_fast_rep2',
        ),
    },
    'controller': {
        'train': (
            'pid/B2_circle_fast_rep1',
            'pid/B2_circle_fast_rep2',
            'pid/B2_circle_fast_rep3',
            'pid/B2_circle_medium_rep1',
            'pid/B2_circle_medium_rep2',
            'pid/B2_circle_medium_rep3',
            'pid/B2_circle_slow_rep1',
            'pid/B2_circle_slow_rep2',
            'pid/B2_circle_slow_rep3',
            'pid/B3_figure8_fast_rep1',
            'pid/B3_figure8_fast_rep2',
            'pid/B3_figure8_medium_rep1',
            'pid/B3_figure8_medium_rep2',
            'pid/B3_figure8_slow_rep1',
            'pid/B3_figure8_slow_rep2',
            'pid/B3_figure8_slow_rep3',
            'pid/B5_helix_fast_rep1',
            'pid/B5_helix_fast_rep2',
            'pid/B5_helix_fast_rep3',
            'pid/B5_helix_medium_rep1',
            'pid/B5_helix_medium_rep2',
            'pid/B5_helix_medium_rep3',
            'pid/B5_helix_rep1',
            'pid/B5_helix_slow_rep1',
            'pid/B5_helix_slow_rep2',
            'pid/B6_linear_ramp_rep2',
            'pid/B6_linear_ramp_rep3',
            'pid/B6_linear_ramp_rep4',
            'pid/B7_oval_fast_rep1',
            'pid/B7_oval_fast_rep2',
            'pid/B7_oval_fast_rep3',
            'pid/B7_oval_medium_rep1',
            'pid/B7_oval_medium_rep2',
            'pid/B7_oval_medium_rep3',
            'pid/B7_oval_slow_rep2',
            'pid/B7_oval_slow_rep3',
            'pid/B9_trefoil_fast_rep1',
            'pid/B9_trefoil_fast_rep2',
            'pid/B9_trefoil_medium_rep1',
            'pid/B9_trefoil_medium_rep2',
            'pid/B9_trefoil_medium_rep3',
            'pid/B9_trefoil_medium_rep4',
            'pid/B9_trefoil_slow_rep1',
            'pid/B9_trefoil_slow_rep2',
            'pid/B9_trefoil_slow_rep3',
            'pid/B9_trefoil_slow_rep4',
            'pid/B9_trefoil_slow_rep5',
            'pid/B9_trefoil_slow_rep6',
        ),
        'validation': (
            'pid/B2_circle_fast_rep3',
            'pid/B2_circle_slow_rep2',
            'pid/B3_figure8_medium_rep2',
            'pid/B5_helix_fast_rep2',
            'pid/B5_helix_rep1',
            'pid/B6_linear_ramp_rep4',
            'pid/B7_oval_medium_rep2',
            'pid/B9_trefoil_fast_rep2',
            'pid/B9_trefoil_slow_rep1',
            'pid/B9_trefoil_slow_rep6',
        ),
        'test': (
            'mellinger/B9_trefoil_medium_rep1',
            'mellinger/B9_trefoil_medium_rep2',
            'mellinger/B9_trefoil_medium_rep3',
            'mellinger/B9_trefoil_medium_rep5',
            'mellinger/B9_trefoil_slow_rep1',
            'mellinger/B9_trefoil_slow_rep2',
            'mellinger/B9_trefoil_slow_rep3',
            'mellinger/B9_trefoil_slow_rep4',
            'mellinger/B9_trefoil_slow_rep5',
        ),
    },
    'battery': {
        'train': (
            'pid/B2_circle_slow_rep2',
            'pid/B3_figure8_fast_rep1',
            'pid/B3_figure8_medium_rep1',
            'pid/B3_figure8_slow_rep1',
            'pid/B3_figure8_slow_rep2',
            'pid/B3_figure8_slow_rep3',
            'pid/B5_helix_fast_rep1',
            'pid/B5_helix_medium_rep2',
            'pid/B5_helix_medium_rep3',
            'pid/B5_helix_rep1',
            'pid/B5_helix_slow_rep1',
            'pid/B7_oval_fast_rep2',
            'pid/B7_oval_medium_rep1',
            'pid/B7_oval_medium_rep2',
            'pid/B7_oval_medium_rep3',
            'pid/B9_trefoil_fast_rep1',
            'pid/B9_trefoil_medium_rep1',
            'pid/B9_trefoil_medium_rep3',
            'pid/B9_trefoil_medium_rep4',
            'pid/B9_trefoil_slow_rep1',
            'pid/B9_trefoil_slow_rep2',
            'pid/B9_trefoil_slow_rep3',
            'pid/B9_trefoil_slow_rep4',
            'pid/B9_trefoil_slow_rep5',
        ),
        'validation': (
            'pid/B3_figure8_medium_rep1',
            'pid/B5_helix_medium_rep2',
            'pid/B7_oval_medium_rep1',
            'pid/B9_trefoil_medium_rep3',
            'pid/B9_trefoil_slow_rep4',
        ),
        'test': (
            'pid/B2_circle_fast_rep2',
            'pid/B2_circle_medium_rep2',
            'pid/B2_circle_medium_rep3',
            'pid/B3_figure8_fast_rep2',
            'pid/B3_figure8_medium_rep2',
            'pid/B5_helix_medium_rep1',
            'pid/B5_helix_slow_rep2',
            'pid/B6_linear_ramp_rep2',
            'pid/B6_linear_ramp_rep4',
            'pid/B7_oval_slow_rep3',
            'pid/B9_trefoil_fast_rep2',
            'pid/B9_trefoil_medium_rep2',
        ),
    },
}
# fmt: on

