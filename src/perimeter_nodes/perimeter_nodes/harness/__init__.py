"""Playing bags to the graph and recording what it publishes: the flow-controlled replay of
`perimeter replay` (`replay`, `player`) and the live runs of `perimeter stream`, the live tests and
benchmarks (`live`). Nodes never import it."""
