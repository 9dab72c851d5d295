"""One function per command, callable from Python; each wires a source, a core, a store and workers."""
