"""Compares registry.Config with mmengine.Config on every config file under the given folders.

Not a test (it needs configs from elsewhere): ``python tests/registry/mmengine_parity.py DIR ...``
prints, per folder, how many configs both load to the same content (strict about types: 1 != 1.0,
list != tuple), how many differ, how many only mmengine refuses (and whether ours refuses too),
and how many only ours refuses, naming the files that differ or fail on our side only. With
``--yaml-dumps``, each config both load the same is also dumped to YAML by each side and read back
by the other; ``yaml_crossover`` counts those that come back with the same content both ways.
"""
import argparse
import sys
import tempfile
import warnings
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from registry import Config  # noqa: E402


def canonical(value):
    if isinstance(value, dict):
        return ("dict", sorted(((repr(k), canonical(v)) for k, v in value.items())))
    if isinstance(value, (list, tuple)):
        return (type(value).__name__, [canonical(v) for v in value])
    return (type(value).__name__, value)


def yaml_crossover(path: Path) -> bool:
    """Whether mmengine reads our YAML dump of ``path`` and we read its, to the same content."""
    import mmengine
    expected = canonical(Config.fromfile(str(path), import_custom_modules=False).to_dict())
    with tempfile.TemporaryDirectory() as tmp:
        ours, theirs = f"{tmp}/ours.yaml", f"{tmp}/theirs.yaml"
        Config.fromfile(str(path), import_custom_modules=False).dump(ours)
        mmengine.Config.fromfile(str(path), import_custom_modules=False).dump(theirs)
        try:
            return (canonical(mmengine.Config.fromfile(ours, import_custom_modules=False).to_dict())
                    == expected and
                    canonical(Config.fromfile(theirs, import_custom_modules=False).to_dict()) == expected)
        except Exception:  # noqa: BLE001
            return False


def compare(folder: Path, yaml_dumps: bool) -> dict:
    import mmengine
    counts = dict(same=0, differ=0, both_refuse=0, only_mmengine_refuses=0, only_ours_refuses=0)
    if yaml_dumps:
        counts["yaml_crossover"] = 0
    paths = sorted(p for p in folder.rglob("*") if p.suffix in (".py", ".yaml", ".yml", ".json"))
    for path in paths:
        if path.name == "__init__.py":
            continue
        results = []
        for cls in (mmengine.Config, Config):
            try:
                results.append(canonical(cls.fromfile(str(path), import_custom_modules=False).to_dict()))
            except Exception as e:  # noqa: BLE001 - counting failures is the point
                results.append(e)
        theirs, ours = results
        if isinstance(theirs, Exception):
            counts["both_refuse" if isinstance(ours, Exception) else "only_mmengine_refuses"] += 1
        elif isinstance(ours, Exception):
            counts["only_ours_refuses"] += 1
            print(f"  ours refuses {path}: {type(ours).__name__}: {ours}")
        elif ours == theirs:
            counts["same"] += 1
            if yaml_dumps and yaml_crossover(path):
                counts["yaml_crossover"] += 1
            elif yaml_dumps:
                print(f"  YAML dumps do not cross over: {path}")
        else:
            counts["differ"] += 1
            print(f"  differs: {path}")
    return counts


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", nargs="+", type=Path)
    parser.add_argument("--yaml-dumps", action="store_true", help="also check YAML dumps both ways")
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    for folder in args.folders:
        print(folder, compare(folder, args.yaml_dumps))


if __name__ == "__main__":
    main()
