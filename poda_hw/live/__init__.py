"""Live puppetry: commands from any input (keyboard, gamepad, OSC, a show file, the Python API) applied
to a running engine, each validated as a whole (docs/live.md)."""
