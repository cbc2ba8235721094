"""Running the graph: each node in its own process under a supervisor that restarts the dead, a
lifecycle manager that brings the nodes up in pipeline order (`supervisor`), and the params files
they read (`params`). Used by `perimeter launch` and the replay/stream harness; nodes never import it."""
