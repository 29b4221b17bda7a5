# The textbook potential field, attraction plus repulsion only (bcf_trl.priors.navigation.ClassicAPFController):
# no vortex, boundary following or hysteresis, so it oscillates and stalls in local minima in front of
# obstacles, like the APF of the paper (SPL 0.299). The issue-15 prior-competence ablation.
name: apf_classic
sigma_d: 0.5          # floor of the prior's std, in action units
sigma_model: 0.05     # m, laser noise the Monte-Carlo prior assumes
options:
  attractive_gain: 1.0      # zeta, force per metre of goal distance
  attractive_radius: 1.0    # m, d*: quadratic potential within it, conic (constant pull) beyond
  repulsive_gain: 0.02      # eta of each beam's hit (summed over the 60 beams; 0.5 eta (1/d - 1/d0)^2): a wall
                            # across the way balances the far goal's pull of 1 at about 0.5 m clearance
  influence: 1.0            # m, d0: clearance from the robot's surface beyond which a hit does not repel
  min_clearance: 0.01       # m, floor of the clearance (a hit at 0 m stays finite)
  heading_gain: 1.5         # angular command per radian of the force's heading
  linear_gain: 1.0          # linear command per unit of the force's forward component
