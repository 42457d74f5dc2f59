/* Rigid-body equations of motion of robot + leg (paper sec. 4.1, eqs. 8-16).
 * Implemented by the generated kaf_rigid_body_gen.c (see fmus/plant/derive.py).
 * Coordinates q = (theta, phi, alpha, psi) in rad; parameters p[] as listed in the generated file. */
#ifndef KAF_RIGID_BODY_H
#define KAF_RIGID_BODY_H

#define KAF_RB_NP 42  /* 4 bodies x (m, cx, cy, cz, Ixx, Iyy, Izz, Ixy, Ixz, Iyz) + z_B + g */

void kaf_rb_mass_upper(const double q[4], const double p[KAF_RB_NP], double out[10]);
void kaf_rb_bias(const double q[4], const double qd[4], const double p[KAF_RB_NP], double out[4]);
void kaf_rb_energy(const double q[4], const double qd[4], const double p[KAF_RB_NP], double out[2]);

#endif
