"""The lessons shipped with flexarm: one Markdown file each with a TOML front matter (package
data of app.labs, read with importlib.resources by app/lessons.py)."""
