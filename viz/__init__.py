"""micromacro.viz: the browser viewer (meshcat). The core never imports this package."""
