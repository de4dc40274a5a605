"""Long-range navigation on a topological map built and localised by the world model (design.md §10):
the graph and its file (:mod:`.graph`), place scores (:mod:`.scoring`), `lwmnav map build`
(:mod:`.build`), localisation (:mod:`.localise`), the navigator (:mod:`.navigator`),
`lwmnav map show` (:mod:`.show`) and `lwmnav eval nav --mode topomap` (:mod:`.evaluate`)."""
