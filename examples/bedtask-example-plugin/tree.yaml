# The example plug-in's strategy, checker and node type at work, by their entry-point names.
#
#   bedtask run examples/bedtask-example-plugin/tree.yaml --driver stub --out /tmp/example-run
version: 1

description: One side of the bed made with the plug-in's nearest-corner strategy, Settle and blanket-depth check.

run:
  driver: stub
  strategy: nearest-corner
  strategies:
    nearest-corner: {end: foot}
  rollouts: 1

tree:
  type: Sequence
  name: Make the bottom side
  memory: true
  children:
    - type: MoveToSide
      side: bottom
    - type: FailureIsSuccess
      child:
        type: Retry
        num_failures: 3
        child:
          type: RecordAttempt
          child:
            type: Sequence
            memory: true
            children:
              - type: Perceive
              - type: SelectPickPoint
              - type: GraspPull
              - type: Settle
                ticks: 2
              - type: CheckCoverage
                checker: blanket-depth
                threshold: 0.5
