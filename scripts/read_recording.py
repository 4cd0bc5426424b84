#!/usr/bin/env python3
"""What a fault-lab recording (.rrd) holds, read with Rerun's own Python SDK (rerun-sdk 0.36.3,
`pip install rerun-sdk==0.36.3`): its properties (program, command line, origin, model, seed,
ω_ring's source), the layout it opens with (each view of its blueprint: name, kind, the
entities it shows) and its entities with their row counts, printed as JSON.

Usage: python scripts/read_recording.py session.rrd
"""

import json
import sys

from rerun.experimental import RrdReader


def read(path):
    reader = RrdReader(path)
    recordings = reader.recordings()
    if not recordings:
        raise SystemExit(f"{path}: no recording in it")
    properties, entities = {}, {}
    for chunk in reader.stream(store=recordings[0]):
        entity = str(chunk.entity_path)
        batch = chunk.to_record_batch()
        entities[entity] = entities.get(entity, 0) + batch.num_rows
        if entity.startswith("/__properties/") and "TextDocument:text" in batch.schema.names:
            for value in batch.column("TextDocument:text").to_pylist():
                if value:
                    # a property sent again (ω_ring once a knock measures it) replaces
                    properties[entity.rsplit("/", 1)[1]] = value[0]
    views = {}
    for blueprint in reader.blueprints():
        for chunk in reader.stream(store=blueprint):
            entity = str(chunk.entity_path)
            if not entity.startswith("/view/"):
                continue
            view_id = entity.split("/")[2]
            view = views.setdefault(view_id, {"name": None, "kind": None, "contents": []})
            batch = chunk.to_record_batch()
            columns = {
                "ViewBlueprint:display_name": "name",
                "ViewBlueprint:class_identifier": "kind",
            }
            for column, key in columns.items():
                if column in batch.schema.names:
                    for value in batch.column(column).to_pylist():
                        if value:
                            view[key] = value[0]
            if "ViewContents:query" in batch.schema.names:
                for value in batch.column("ViewContents:query").to_pylist():
                    if value:
                        view["contents"] = list(value)
    return {
        "recordings": len(recordings),
        "blueprints": len(reader.blueprints()),
        "properties": properties,
        "views": sorted(views.values(), key=lambda v: v["name"] or ""),
        "entities": entities,
    }


if __name__ == "__main__":
    if len(sys.argv) != 2:
        raise SystemExit(__doc__)
    print(json.dumps(read(sys.argv[1]), indent=1, ensure_ascii=False))
