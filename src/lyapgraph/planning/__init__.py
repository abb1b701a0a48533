"""Trees and graphs (Algorithms 2 and 3), execution, the node-count sweep."""
