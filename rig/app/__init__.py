"""What each ``rig`` command does, below the CLI: the CLI parses arguments, calls one function
here and prints what it returns. Errors a user can act on leave as themselves (or as
``Failure``) and are turned into one line in one place, ``rig.app.errors``."""
