subtrees:
  make_side:
    args: [side]
    tree: {type: MoveToSide, side: "${side}"}
tree:
  type: Subtree
  use: make_sid
  args: {side: top}
