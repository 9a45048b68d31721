# Domain randomisation: every world draws its family (`mix.weights`, equal by default), its size on the canvas, its
# static density (per family in `mix.densities`) and its layout parameters from ranges.
kind: mix
height: 64
width: 64
size: [32, 64]
static_density: 0.0
layout:
  corridor: [1, 4]
  room: [6, 12]
  door: [1, 2]
  extra_doors: [0.2, 0.8]
  shelf_length: [4, 12]
  shelf_depth: [1, 3]
  aisle: [1, 3]
  margin: [1, 6]
mix:
  densities: {random: [0.05, 0.3], maze: [0.0, 0.02], rooms: [0.0, 0.05], warehouse: [0.0, 0.05]}
