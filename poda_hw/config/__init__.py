"""Reading TOML with positions: every value knows its file, line and key, so a problem names them."""
