"""Cable spans: the certified enclosure of the base anchors, the span polyhedra and membership."""
