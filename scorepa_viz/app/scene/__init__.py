"""The scene of a session: node primitives (nodes.py), and the layout and drawing of its rows (stage.py)."""
