from ccm_cli.methods import Method, register  # noqa: F401
