subtrees:
  make_side:
    args: [side]
    tree: {type: MoveToSide, side: "${side}"}
tree:
  type: Subtree
  use: make_side
  args:
    side: top
    sde: bottom
