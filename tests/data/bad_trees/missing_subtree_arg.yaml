subtrees:
  make_side:
    args: [side]
    tree: {type: MoveToSide, side: "${side}"}
tree:
  type: Sequence
  children:
    - type: Subtree
      use: make_side
