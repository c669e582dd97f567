tree:
  type: CheckCoverage
  checker: imag
