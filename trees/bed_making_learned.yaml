# The paper's full system: the learned grasp network picks the points and the learned success network
# decides when a side is covered (both trained by `bedtask train`; the defaults ship in bedtask/models/).
# The tree is the paper's make_side sub-tree of trees/bed_making.yaml with the `learned` checker.
#
#   bedtask run trees/bed_making_learned.yaml --driver sim-hsr --rollouts 3
version: 1

description: The paper's bed-making task with the learned pick point and the learned coverage check.

run:
  driver: sim-hsr
  strategy: learned
  blanket: white
  rollouts: 3
  seed: 0
  out: runs/bed_making_learned
  max_ticks: 100000

tree:
  type: Sequence
  name: "Make the bed"
  memory: true
  children:
    - type: MeasureCoverage
      name: "Coverage at start"
      label: start
      blackboard: {coverage: /bed/coverage_start}
    - type: Subtree
      file: bed_making.yaml
      use: make_side
      args: {side: bottom, checker: learned, threshold: null}   # null: the success network's 0.5
    - type: Subtree
      file: bed_making.yaml
      use: make_side
      args: {side: top, checker: learned, threshold: null}
    - type: MeasureCoverage
      name: "Coverage at end"
      label: end
      blackboard: {coverage: /bed/coverage_end}
