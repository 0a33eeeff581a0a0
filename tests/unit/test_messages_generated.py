"""common/messages.py is what the generator makes of the schemas as they are now.

Regenerating takes about two seconds, one of them importing datamodel-code-generator.
"""

from __future__ import annotations

import difflib

from common import messages, messages_gen, schemas


def test_the_checked_in_messages_are_generated_from_the_schemas(tmp_path):
    out = tmp_path / "messages.py"
    messages_gen.main(["--output", str(out)])
    fresh, checked_in = out.read_text(), messages_gen.OUTPUT.read_text()
    diff = "".join(
        list(
            difflib.unified_diff(
                checked_in.splitlines(keepends=True),
                fresh.splitlines(keepends=True),
                "common/messages.py",
                "generated now",
            )
        )[:40]
    )
    assert fresh == checked_in, (
        f"common/messages.py differs from the schemas; run `{messages_gen.COMMAND}`:\n{diff}"
    )


def test_every_message_is_a_class_with_its_schemas_fields():
    names = set(messages_gen.message_schemas())
    assert {"PoseEstimate", "Path", "DepthFrame", "PlanRequest"} <= names
    for name in names:
        cls = getattr(messages, name)
        assert set(cls.__annotations__) == set(schemas.get(name).raw["properties"]), name
