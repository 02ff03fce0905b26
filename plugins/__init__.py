"""The project's own analysis stages. Each subpackage is registered in pyproject.toml under the
entry-point group ``uvrsab.stages``, exactly as a third-party plugin would be."""
