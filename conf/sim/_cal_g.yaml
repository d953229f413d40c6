defaults: [default, _self_]
lights:
  green_s: 10.0
