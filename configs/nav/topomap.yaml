# Long-range navigation on topological maps (issue #24, design.md §10):
#   lwmnav eval nav --config configs/nav/topomap.yaml --navigators topomap:runs/demo/wm,planner:runs/demo/wm
# In each held-out world three prior traversals of 150 m are recorded and mapped first; episodes
# of 10-40 m of shortest path then start anywhere, and most cross rooms.
mode: topomap
episodes: {count: 20, min_m: 10.0, max_m: 40.0}
success: {max_steps: 250}
length_edges_m: [20.0, 30.0]
worlds: 10
topomap:
  traversals: 3
  traversal_m: 150.0
  route_spacing_m: 2.0
  map: {node_spacing_m: 1.0, retrieve: 8, max_residual_m: 0.15, support_residual_m: 0.3}
  navigation: {lookahead: 2, final_m: 2.0}
