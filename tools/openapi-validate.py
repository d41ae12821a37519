#!/usr/bin/env python3
"""Validates request bodies against a named schema of OpenAI's published OpenAPI document.

    tools/openapi-validate.py [--openapi FILE] SCHEMA BODY.json...
    tools/openapi-validate.py [--openapi FILE] --batch-lines INPUT.jsonl...
    tools/openapi-validate.py [--openapi FILE] --form SCHEMA FIELDS.json...

SCHEMA is a name under #/components/schemas (CreateChatCompletionRequest,
CreateBatchRequest, ...). The document is OpenAPI 3.1, whose component schemas are JSON
Schema 2020-12: it is loaded once and registered whole, so that every
"#/components/schemas/..." reference resolves against it (referencing.Registry).

--batch-lines checks each line of Batch API input files: custom_id a string, method POST,
url one of the endpoints CreateBatchRequest allows, and body valid against the request
schema of that endpoint (CreateChatCompletionRequest for /v1/chat/completions; the
document has no schema of the line itself).

--form checks the fields of a multipart upload (a JSON object of field name -> value, a
file field given as any string) against SCHEMA (CreateFileRequest).

The document: --openapi, else $RAR_OPENAPI, else <source>/../shared/openai/openapi.yaml.
Prints one line per invalid body naming the file, the line and what is wrong, and exits
1 when any is invalid, 2 on a usage problem (no document, unknown schema).
"""

import argparse
import json
import os
import sys

import jsonschema
import referencing
import referencing.jsonschema
import yaml

DOC_URI = "urn:openai-openapi"
ENDPOINT_SCHEMAS = {"/v1/chat/completions": "CreateChatCompletionRequest"}


def die(message):
    print(f"openapi-validate: {message}", file=sys.stderr)
    sys.exit(2)


def find_document(given):
    if given:
        return given
    if os.environ.get("RAR_OPENAPI"):
        return os.environ["RAR_OPENAPI"]
    here = os.path.dirname(os.path.abspath(__file__))
    return os.path.join(here, "..", "..", "shared", "openai", "openapi.yaml")


def load_document(path):
    if not os.path.isfile(path):
        die(f"{path}: no such file (set RAR_OPENAPI or --openapi)")
    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    with open(path, encoding="utf-8") as f:
        return yaml.load(f, Loader=loader)


class Validators:
    def __init__(self, document):
        self.document = document
        resource = referencing.Resource(
            contents=document, specification=referencing.jsonschema.DRAFT202012
        )
        self.registry = referencing.Registry().with_resource(DOC_URI, resource)
        self.cache = {}

    def schemas(self):
        return self.document.get("components", {}).get("schemas", {})

    def get(self, name):
        if name not in self.schemas():
            die(f"no schema '{name}' under #/components/schemas")
        if name not in self.cache:
            schema = {"$ref": f"{DOC_URI}#/components/schemas/{name}"}
            self.cache[name] = jsonschema.Draft202012Validator(schema, registry=self.registry)
        return self.cache[name]

    def problems(self, name, body):
        errors = sorted(self.get(name).iter_errors(body), key=lambda e: list(e.path))
        out = []
        for e in errors:
            where = "/".join(str(p) for p in e.absolute_path) or "(the body)"
            out.append(f"{where}: {e.message[:300]}")
        return out

    def batch_endpoints(self):
        props = self.schemas()["CreateBatchRequest"]["properties"]
        return props["endpoint"]["enum"]


def read_json(path):
    with open(path, encoding="utf-8") as f:
        return json.load(f)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--openapi", help="the OpenAPI document (default: $RAR_OPENAPI, ../shared)")
    ap.add_argument("--batch-lines", action="store_true", help="files are Batch API input JSONL")
    ap.add_argument("--form", action="store_true", help="files hold multipart form fields")
    ap.add_argument("args", nargs="+", help="SCHEMA FILE... (FILE... with --batch-lines)")
    a = ap.parse_args()
    v = Validators(load_document(find_document(a.openapi)))

    bad = 0
    checked = 0
    if a.batch_lines:
        endpoints = v.batch_endpoints()
        for path in a.args:
            with open(path, encoding="utf-8") as f:
                for n, text in enumerate(f, 1):
                    if not text.strip():
                        continue
                    checked += 1
                    where = f"{path}:{n}"
                    try:
                        line = json.loads(text)
                    except json.JSONDecodeError as e:
                        print(f"{where}: not JSON: {e}")
                        bad += 1
                        continue
                    problems = []
                    if not isinstance(line, dict):
                        problems.append("the line is not an object")
                        line = {}
                    if not isinstance(line.get("custom_id"), str) or not line.get("custom_id"):
                        problems.append("custom_id: not a non-empty string")
                    if line.get("method") != "POST":
                        problems.append("method: not POST")
                    url = line.get("url")
                    if url not in endpoints:
                        problems.append(f"url: {url!r} is not one of {endpoints}")
                    extra = set(line) - {"custom_id", "method", "url", "body"}
                    if extra:
                        problems.append(f"unknown fields {sorted(extra)}")
                    schema = ENDPOINT_SCHEMAS.get(url)
                    if schema:
                        problems += ["body/" + p for p in v.problems(schema, line.get("body"))]
                    for p in problems:
                        print(f"{where}: {p}")
                    bad += 1 if problems else 0
    else:
        name, paths = a.args[0], a.args[1:]
        if not paths:
            ap.error("give SCHEMA and at least one FILE")
        v.get(name)
        for path in paths:
            checked += 1
            try:
                body = read_json(path)
            except (OSError, json.JSONDecodeError) as e:
                print(f"{path}: cannot read: {e}")
                bad += 1
                continue
            problems = v.problems(name, body)
            for p in problems:
                print(f"{path}: {name}: {p}")
            bad += 1 if problems else 0
    print(f"openapi-validate: {checked - bad} of {checked} valid")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
