subtrees:
  make_side:
    args: [side]
    tree:
      type: MoveToSide
      side: "${sid}"
tree:
  type: Subtree
  use: make_side
  args: {side: top}
