# The paper's tree from trees/bed_making.yaml, included from another file, on the stub driver with the
# simulator-truth checker (the stub's head camera does not see the whole near half of the bed).
run:
  driver: stub
  strategy: oracle
  rollouts: 2
tree:
  type: Sequence
  name: "Make the bed (stub)"
  children:
    - type: MeasureCoverage
      label: start
      blackboard: {coverage: /bed/coverage_start}
    - type: Subtree
      file: ../../../trees/bed_making.yaml
      use: make_side
      name: "Bottom side"
      args: {side: bottom, checker: truth, threshold: 0.75}
    - type: Subtree
      file: ../../../trees/bed_making.yaml
      use: make_side
      args: {side: top, checker: truth, threshold: 0.75, attempts: 2}
    - type: MeasureCoverage
      label: end
      blackboard: {coverage: /bed/coverage_end}
