"""What a user writes: the scenario schema (``scenario``, its robot section
``implementation``, the shared field types ``fields``), bounded YAML
(``yamlload``), paths named in a file (``paths``), grids (``ranges``), brick
timing profiles (``timing``), the packaged examples (``examples``) and what a
plant's name means for files and figures (``plants``)."""
