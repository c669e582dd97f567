tree:
  type: Inverter
  child:
    - type: Success
