/* Shared scalar helpers and status messages. */
#include "quadadrc/qa_types.h"

const char *qa_status_message(int status)
{
    switch (status) {
    case QA_OK: return "ok";
    case QA_ERR_NULL: return "a required argument is NULL";
    case QA_ERR_ORDER: return "observer order r must be 1, 2 or 3";
    case QA_ERR_NONFINITE: return "a parameter is NaN or infinite";
    case QA_ERR_NOT_HURWITZ: return "observer/control gains are not Hurwitz (every pole must have a negative real part)";
    case QA_ERR_DT: return "time step must be positive and the plant step must not exceed the controller period";
    case QA_ERR_METHOD: return "unknown method or kind";
    case QA_ERR_PARAM: return "a parameter is out of its allowed range";
    case QA_ERR_CAPACITY: return "output buffer too small for the requested run";
    case QA_ERR_UNSTABLE: return "the discretized observer is unstable at this sample time (reduce dt or the observer bandwidth)";
    case QA_ERR_DIVERGED: return "the simulated state diverged (non-finite or beyond 1e6)";
    default: return "unknown status code";
    }
}

qa_real qa_spow(qa_real a, qa_real p)
{
    if (a == 0) return QA_R(0.0);
    if (p == 0) return qa_sign(a);
    return qa_sign(a) * QA_POW(QA_FABS(a), p);
}

qa_real qa_wrap_pi(qa_real a)
{
    if (!qa_isfinite(a)) return QA_R(0.0);
    if (a > QA_PI || a <= -QA_PI) { /* one remainder: O(1) for any |a| (a loop is O(|a|)) */
        a = QA_FMOD(a, QA_R(2.0) * QA_PI);          /* (−2π, 2π), the sign of a */
        if (a > QA_PI) a -= QA_R(2.0) * QA_PI;
        else if (a <= -QA_PI) a += QA_R(2.0) * QA_PI;
    }
    return a;
}

long qa_multiple_of(qa_real a, qa_real b)
{
    qa_real q;
    long n;
    if (!(b > 0) || !qa_isfinite(a) || !qa_isfinite(b)) return -1;
    q = a / b;
    if (!(q < (qa_real)QA_MULTIPLE_TOO_MANY)) return QA_MULTIPLE_TOO_MANY;
    n = (long)(q + QA_R(0.5));
    if (n < 1 || QA_FABS(q - (qa_real)n) > QA_R(1e-6) * (q > 1 ? q : QA_R(1.0))) return -1;
    return n;
}
