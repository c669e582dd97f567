# Node substitution: the coverage check is replaced by a test double that fails once and then
# passes, whatever the images say, so each side takes exactly two attempts.
version: 1
name: a substituted coverage check (fails once, then passes)
tree: ../bed_making.yaml
strategy: oracle
driver:
  coverage: [0.6]
substitute:
  CheckCoverage: {statuses: [FAILURE, SUCCESS], eventually: SUCCESS}
expect:
  status: SUCCESS
  attempts: {bottom: 2, top: 2}
  actions: [move bottom, grasp_pull, grasp_pull, move top, grasp_pull, grasp_pull]
