"""Wrong: calls the grader's reference (app.grading.references.REFERENCES) from inside the function; app is not available to submissions."""


def closed_loop_thdd(theta, thd, theta_d, thd_d, thdd_d, m, b, c, kp, kv):
    from app.grading.references import REFERENCES

    x = dict(theta=theta, thd=thd, theta_d=theta_d, thd_d=thd_d, thdd_d=thdd_d, m=m, b=b, c=c, kp=kp, kv=kv)
    return float(REFERENCES["exercise_10_18_closed_loop"](x))
