subtrees:
  attempts:
    args: [n]
    tree:
      type: Retry
      num_failures: "${n}"
      child: {type: Failure}
tree:
  type: Subtree
  use: attempts
  args: {n: many}
