"""The GUI of a session: its folders of controls (layout.py) and what each control does (callbacks.py)."""
