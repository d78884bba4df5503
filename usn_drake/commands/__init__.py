"""The ``usn-drake`` subcommands, one module each (or one per small family): each module's
``add_parser(subparsers)`` declares its arguments and handler, and the handler imports the heavy
libraries (torch, pydrake, trimesh, numba) itself, so that the command line starts light."""
