"""Write `common/messages.py`, one TypedDict per message, from the JSON Schemas in `schemas/`.

    .venv/bin/python -m common.messages_gen                 # rewrite common/messages.py
    .venv/bin/python -m common.messages_gen --output FILE   # write it elsewhere

datamodel-code-generator (a dev dependency: only this module imports it) reads every message
schema (one with `x-keys` or `x-query-keys`; world.schema.json describes a file, not a message)
as the definitions of one document, so each message is one class named as its schema. A field
with an enum gets a named Literal, message + field name (`NavStateState`, `PathStatus`), for the
code that holds such a value. Our `x-ndarray` keyword is no JSON Schema: it is handed over as the
generator's `x-python-type`, the numpy array type of the listed dtypes.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from common import schemas

OUTPUT = Path(__file__).with_name("messages.py")
COMMAND = "python -m common.messages_gen"
HEADER = f"""\
# Generated from schemas/*.schema.json by `{COMMAND}`: do not edit, rerun it.
# A message is a dict at runtime; NotRequired marks a field a sender may leave out (validation
# fills in those with a default, so a received message has them)."""

_NOT_FOR_CODE = ("$schema", "$id", "examples", "x-keys", "x-query-keys")


def _for_generator(node: Any) -> Any:
    if isinstance(node, dict):
        if "x-ndarray" in node:
            dtypes = " | ".join(
                f"numpy.{np.dtype(d).type.__name__}" for d in node["x-ndarray"]["dtype"]
            )
            rest = {k: v for k, v in node.items() if k != "x-ndarray"}
            # with no `type` the generator would keep the field's own (none, so Any)
            return {**rest, "type": "object", "x-python-type": f"numpy.typing.NDArray[{dtypes}]"}
        return {k: _for_generator(v) for k, v in node.items()}
    if isinstance(node, list):
        return [_for_generator(v) for v in node]
    return node


def _name_enums(name: str, schema: dict[str, Any]) -> dict[str, Any]:
    props = {
        field: {**sub, "title": name + field.title().replace("_", "")} if "enum" in sub else sub
        for field, sub in schema["properties"].items()
    }
    return {**schema, "properties": props}


def message_schemas() -> dict[str, Any]:
    """Schema name -> the schema as the generator gets it, for every message schema."""
    out = {}
    for name in schemas.names():
        raw = schemas.get(name).raw
        if raw.get("x-keys") or raw.get("x-query-keys"):
            schema = {k: v for k, v in raw.items() if k not in _NOT_FOR_CODE}
            out[name] = _for_generator(_name_enums(name, schema))
    return out


def render() -> str:
    """The text of common/messages.py for the schemas as they are now."""
    from datamodel_code_generator import (
        DataModelType,
        InputFileType,
        LiteralType,
        PythonVersion,
        generate,
    )
    from datamodel_code_generator.format import Formatter

    doc = {"$schema": "http://json-schema.org/draft-07/schema#", "definitions": message_schemas()}
    code = generate(
        json.dumps(doc),
        input_file_type=InputFileType.JsonSchema,
        output_model_type=DataModelType.TypingTypedDict,
        target_python_version=PythonVersion.PY_310,
        enum_field_as_literal=LiteralType.All,
        use_title_as_name=True,
        keep_enum_literal_aliases=True,  # `state: NavStateState`, not the Literal again
        # PEP 728 closed TypedDicts are not understood by mypy yet
        use_closed_typed_dict=False,
        skip_root_model=True,  # the document around the definitions is no message
        collapse_root_models=True,  # `cov: list[float]`, not an alias per item type
        use_schema_description=True,
        use_field_description=True,  # the units and meanings written in the schemas
        use_single_line_docstring=True,
        use_double_quotes=True,
        formatters=[Formatter.BUILTIN],  # the output is ruff-clean as it comes
        disable_timestamp=True,
        custom_file_header=HEADER,
    )
    assert isinstance(code, str), "one document gives one module"
    return code.rstrip("\n") + "\n"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--output", type=Path, default=OUTPUT, help=f"default {OUTPUT}")
    a = p.parse_args(argv)
    a.output.write_text(render())
    print(f"wrote {a.output}")


if __name__ == "__main__":
    main()
