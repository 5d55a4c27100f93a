"""Plain-Python physics of the cosim project (testable without FMI).

Sign convention used everywhere in this package (see ``../shared/DESIGN-STUDY.md``):

* stroke ``q`` [m] and stroke velocity ``v = dq/dt`` [m/s] are positive in
  **compression** (axle moving towards the chassis);
* damper force ``F`` [N] is positive when it **resists compression**, so a passive
  damper satisfies ``F * v >= 0``;
* all quantities are SI.
"""
