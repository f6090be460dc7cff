"""`celldepth-train adapt`: fine-tune a shipped network on a rig's captures (see .cli)."""
