"""``python -m ccm_cli.formats``: regenerate the shipped JSON Schemas."""

from ccm_cli.formats.models import ANIM_SCHEMA_FILE, RIG_SCHEMA_FILE, write_schemas

write_schemas()
print(f"wrote {RIG_SCHEMA_FILE} and {ANIM_SCHEMA_FILE}")
