"""The industrial robot on its rail: DH chain (Eq. 1-2), closed-form IK, rail rule."""
