# The paper's bed-making task (Seita et al., ISRR 2019, Fig. 2) as a behaviour tree.
#
# For each long side of the bed: move there, then up to 4 attempts of
# perceive -> select a pick point -> grasp and pull to the nearest uncovered
# corner -> check whether the near side is covered.  A side whose check never
# passes is given up after the 4th attempt and the robot moves on; giving up
# does not fail the rollout.  Coverage is measured with the top-down camera
# at the start and at the end.
#
#   bedtask run trees/bed_making.yaml --driver sim-hsr --strategy oracle --rollouts 3
#   bedtask show trees/bed_making.yaml          (the tree as text; --dot for Graphviz)
version: 1

description: The paper's bed-making task on both long sides, at most 4 grasps per side.

run:
  driver: sim-hsr
  strategy: oracle
  blanket: white
  rollouts: 3
  seed: 0
  out: runs/bed_making
  max_ticks: 100000

subtrees:
  make_side:
    doc: Move to one long side and make it, with at most `attempts` grasp attempts.
    args:
      - side                        # bottom or top (required)
      - {attempts: 4}               # attempts before the side is given up
      - {checker: image}            # the coverage checker (bedtask.checkers): image, truth, ...
      - {threshold: 0.9}            # near-side coverage that passes the check
    tree:
      type: Sequence
      name: "Make the ${side} side"
      memory: true
      children:
        - type: MoveToSide
          name: "Move to the ${side} side"
          side: "${side}"
        - type: FailureIsSuccess          # a side given up after 4 attempts does not fail the rollout
          name: "Give up after ${attempts} attempts"
          child:
            type: Retry
            name: "Up to ${attempts} attempts"
            num_failures: "${attempts}"
            child:
              type: RecordAttempt
              name: "Attempt"
              coverage: top               # coverage before/after each attempt, from the top-down camera
              child:
                type: Sequence
                name: "Grasp and pull"
                memory: true
                children:
                  - type: Perceive
                  - type: SelectPickPoint   # the run's strategy (--strategy)
                  - type: GraspPull
                    beyond: 0.03
                    above: 0.01
                  - type: CheckCoverage
                    checker: "${checker}"
                    threshold: "${threshold}"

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
      use: make_side
      args: {side: bottom}
    - type: Subtree
      use: make_side
      args: {side: top}
    - type: MeasureCoverage
      name: "Coverage at end"
      label: end
      blackboard: {coverage: /bed/coverage_end}
