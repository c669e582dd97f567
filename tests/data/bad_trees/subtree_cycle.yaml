subtrees:
  loop:
    tree:
      type: Sequence
      children:
        - type: Subtree
          use: loop
tree:
  type: Subtree
  use: loop
