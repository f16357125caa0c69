#!/usr/bin/env python3
"""check-report-schema.py SCHEMA REPORT...: each REPORT (a run's report.json) is valid
against SCHEMA (docs/report.schema.json, the typed report's JSON Schema; issue 22).

Prints one line per violation (the report, the key path, what is wrong) and exits 1 when
there is any; prints one line per valid report otherwise.
"""
import json
import sys

import jsonschema


def main():
    if len(sys.argv) < 3:
        print("usage: check-report-schema.py SCHEMA REPORT...", file=sys.stderr)
        return 2
    with open(sys.argv[1]) as f:
        schema = json.load(f)
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    validator = cls(schema)
    bad = 0
    for path in sys.argv[2:]:
        with open(path) as f:
            report = json.load(f)
        errors = sorted(validator.iter_errors(report), key=lambda e: list(e.absolute_path))
        for e in errors:
            where = "/".join(str(p) for p in e.absolute_path) or "(top level)"
            print(f"check-report-schema: {path}: {where}: {e.message[:300]}")
        bad += len(errors)
        if not errors:
            print(f"check-report-schema: {path}: valid against {sys.argv[1]}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
