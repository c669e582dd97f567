tree:
  type: Sequence
  children:
    - type: Success
    - type: FailureIsSuccess
      name: "give up"
