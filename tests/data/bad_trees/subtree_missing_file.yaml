tree:
  type: Subtree
  file: no_such_tree.yaml
