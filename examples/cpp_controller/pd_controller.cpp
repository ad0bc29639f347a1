// pd_controller.cpp: examples/pd_controller.py's PDInternalForce in C++17, as a compiled
// controller library (the C ABI of include/dualarm_controller.h), one file.
//
// Computed-torque PD on the object pose, a PI loop on the internal (squeeze) force, damping of
// the squeeze rate, for the point grasp of a planar scenario; the arms' dynamics (M q_dd + h,
// eq. 1) compensated and joint damping in each arm's null space. The model comes from the
// scenario the host hands over (JSON, its model inline). Exceptions never cross the ABI: each
// entry point turns them into the error code and message the header asks for.
//
//   cmake -S examples/cpp_controller -B build && cmake --build build
//   (or: c++ -std=c++17 -O2 -shared -fPIC -Iinclude examples/cpp_controller/pd_controller.cpp
//        -o libpd_controller_cpp.so)
//   dualarm validate --scenario models/paper_rac.json --variant pads
//       --controller build/libpd_controller_cpp.so

#include <array>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "dualarm_controller.h"

namespace {

constexpr double kPi = 3.14159265358979323846;

// ---- a small JSON reader (numbers, strings, arrays, objects) --------------------------------

struct Json {
    enum Kind { Null, Bool, Number, String, Array, Object } kind = Null;
    double number = 0.0;
    std::string text;
    std::vector<Json> items;
    std::map<std::string, Json> members;

    const Json& operator[](const std::string& key) const {
        static const Json none;
        auto it = members.find(key);
        return it == members.end() ? none : it->second;
    }
    double num(const char* what) const {
        if (kind != Number) throw std::runtime_error(std::string(what) + ": a number needed");
        return number;
    }
    std::vector<double> nums(const char* what, size_t n) const {
        if (kind != Array || items.size() != n)
            throw std::runtime_error(std::string(what) + ": " + std::to_string(n) + " numbers needed");
        std::vector<double> out;
        for (const Json& x : items) out.push_back(x.num(what));
        return out;
    }
};

class Parser {
  public:
    explicit Parser(const char* s) : s_(s) {}
    Json value(int depth = 0) {
        if (depth > 64) fail();
        skip();
        Json v;
        if (*s_ == '{' || *s_ == '[') {
            const char close = *s_ == '{' ? '}' : ']';
            v.kind = close == '}' ? Json::Object : Json::Array;
            ++s_;
            skip();
            if (*s_ == close) return ++s_, v;
            for (;;) {
                skip();
                if (v.kind == Json::Object) {
                    std::string key = string();
                    skip();
                    if (*s_++ != ':') fail();
                    v.members[key] = value(depth + 1);
                } else {
                    v.items.push_back(value(depth + 1));
                }
                skip();
                if (*s_ == ',') {
                    ++s_;
                    continue;
                }
                if (*s_++ != close) fail();
                return v;
            }
        }
        if (*s_ == '"') {
            v.kind = Json::String;
            v.text = string();
        } else if (!std::strncmp(s_, "true", 4) || !std::strncmp(s_, "false", 5)) {
            v.kind = Json::Bool;
            v.number = *s_ == 't';
            s_ += *s_ == 't' ? 4 : 5;
        } else if (!std::strncmp(s_, "null", 4)) {
            s_ += 4;
        } else {
            char* end = nullptr;
            v.kind = Json::Number;
            v.number = std::strtod(s_, &end);  // the shortest round-trip text: the exact double
            if (end == s_) fail();
            s_ = end;
        }
        return v;
    }

  private:
    const char* s_;
    [[noreturn]] static void fail() { throw std::runtime_error("scenario_json: not JSON this reader understands"); }
    void skip() {
        while (std::isspace(static_cast<unsigned char>(*s_))) ++s_;
    }
    std::string string() {
        if (*s_ != '"') fail();
        const char* start = ++s_;
        while (*s_ && *s_ != '"') s_ += (*s_ == '\\' && s_[1]) ? 2 : 1;
        if (*s_ != '"') fail();
        return std::string(start, s_++);  // escapes kept as written: keys here never hold any
    }
};

// ---- one planar arm: kinematics and dynamics (eq. 1) ----------------------------------------

using Vec2 = std::array<double, 2>;

struct Arm {
    int n = 0;
    Vec2 base{};
    double base_angle = 0.0;
    std::vector<double> l, m, inertia;

    struct Chain {
        std::vector<Vec2> p, c, e;  // joints (p[n]: the tip), link COMs, link directions
    };

    Chain chain(const double* q) const {
        Chain ch;
        double th = base_angle;
        Vec2 pos = base;
        for (int k = 0; k < n; ++k) {
            th += q[k];
            const Vec2 e{std::cos(th), std::sin(th)};
            ch.e.push_back(e);
            ch.p.push_back(pos);
            ch.c.push_back({pos[0] + 0.5 * l[k] * e[0], pos[1] + 0.5 * l[k] * e[1]});
            pos = {pos[0] + l[k] * e[0], pos[1] + l[k] * e[1]};
        }
        ch.p.push_back(pos);
        return ch;
    }

    // tip Jacobian rows (2 x n)
    std::array<std::vector<double>, 2> jacobian(const Chain& ch) const {
        std::array<std::vector<double>, 2> j{std::vector<double>(n), std::vector<double>(n)};
        for (int k = 0; k < n; ++k) {
            j[0][k] = -(ch.p[n][1] - ch.p[k][1]);
            j[1][k] = ch.p[n][0] - ch.p[k][0];
        }
        return j;
    }

    Vec2 jdot_qdot(const Chain& ch, const double* qd) const {
        double w = 0.0;
        Vec2 a{0.0, 0.0};
        for (int k = 0; k < n; ++k) {
            w += qd[k];
            a[0] -= l[k] * w * w * ch.e[k][0];
            a[1] -= l[k] * w * w * ch.e[k][1];
        }
        return a;
    }

    // M(q), the pad a point mass at the tip
    std::vector<double> mass_matrix(const Chain& ch, double pad) const {
        std::vector<double> M(n * n);
        const Vec2& t = ch.p[n];
        for (int i = 0; i < n; ++i)
            for (int j = i; j < n; ++j) {
                double s = 0.0;
                for (int k = j; k < n; ++k) {
                    const Vec2 di{ch.c[k][0] - ch.p[i][0], ch.c[k][1] - ch.p[i][1]};
                    const Vec2 dj{ch.c[k][0] - ch.p[j][0], ch.c[k][1] - ch.p[j][1]};
                    s += m[k] * (di[0] * dj[0] + di[1] * dj[1]) + inertia[k];
                }
                const Vec2 ti{t[0] - ch.p[i][0], t[1] - ch.p[i][1]};
                const Vec2 tj{t[0] - ch.p[j][0], t[1] - ch.p[j][1]};
                s += pad * (ti[0] * tj[0] + ti[1] * tj[1]);
                M[i * n + j] = M[j * n + i] = s;
            }
        return M;
    }

    // Coriolis and centrifugal torques (no gravity: the horizontal plane)
    std::vector<double> bias(const Chain& ch, const double* qd, double pad) const {
        std::vector<Vec2> acom(n);
        Vec2 acc{0.0, 0.0};
        double w = 0.0;
        for (int k = 0; k < n; ++k) {
            w += qd[k];
            const double w2 = w * w;
            acom[k] = {acc[0] - 0.5 * l[k] * w2 * ch.e[k][0], acc[1] - 0.5 * l[k] * w2 * ch.e[k][1]};
            acc = {acc[0] - l[k] * w2 * ch.e[k][0], acc[1] - l[k] * w2 * ch.e[k][1]};
        }
        std::vector<double> h(n);
        for (int i = 0; i < n; ++i) {
            double s = 0.0;
            for (int k = i; k < n; ++k) {
                const Vec2 d{ch.c[k][0] - ch.p[i][0], ch.c[k][1] - ch.p[i][1]};
                s += m[k] * (-d[1] * acom[k][0] + d[0] * acom[k][1]);
            }
            const Vec2 d{ch.p[n][0] - ch.p[i][0], ch.p[n][1] - ch.p[i][1]};
            s += pad * (-d[1] * acc[0] + d[0] * acc[1]);
            h[i] = s;
        }
        return h;
    }
};

// ---- the controller -------------------------------------------------------------------------

class PdInternalForce {
  public:
    static constexpr double K_p = 140.0, K_d = 70.0;  // object pose PD, 1/s^2 and 1/s
    static constexpr double K_fp = 0.5, K_fi = 30.0;  // internal force PI, 1 and 1/s
    static constexpr double K_squeeze = 90.0;         // damping of the squeeze rate, 1/s
    static constexpr double K_null = 20.0;            // joint damping in the null space, 1/s

    explicit PdInternalForce(const dualarm_setup& setup) {
        if (setup.abi != DUALARM_CONTROLLER_ABI || setup.dim != 2 || setup.arms != 2 ||
            setup.grasp != DUALARM_GRASP_POINT)
            throw std::runtime_error("written for a planar point grasp of two arms (ABI 1)");
        const Json s = Parser(setup.scenario_json).value();
        const Json& model = s["model"];
        const Json& arms = model["arms"];
        if (arms.kind != Json::Array || arms.items.size() != 2)
            throw std::runtime_error("model.arms: expected two arms");
        for (int i = 0; i < 2; ++i) {
            const Json& a = arms.items[i];
            Arm& arm = arm_[i];
            arm.n = static_cast<int>(setup.joints[i]);
            const auto base = a["base"].nums("base", 2);
            arm.base = {base[0], base[1]};
            arm.base_angle = a["base_angle"].num("base_angle");
            arm.l = a["lengths"].nums("lengths", arm.n);
            arm.m = a["masses"].nums("masses", arm.n);
            for (int k = 0; k < arm.n; ++k) {
                const Json& in = a["inertias"];
                const bool given = in.kind == Json::Array && static_cast<size_t>(k) < in.items.size() &&
                                   in.items[k].kind == Json::Number;
                arm.inertia.push_back(given ? in.items[k].number : arm.m[k] * arm.l[k] * arm.l[k] / 12.0);
            }
        }
        const Json& obj = model["object"];
        mass_ = obj["mass"].num("object.mass");
        a_ = obj["half_length"].num("object.half_length");
        if (obj["inertia"].kind == Json::Number) {
            inertia_ = obj["inertia"].number;
        } else {
            const auto size = obj["size"].nums("object.size", 2);
            inertia_ = mass_ * (size[0] * size[0] + size[1] * size[1]) / 12.0;
        }
        const Json& pad = model["contact"]["pad_mass"];
        pad_ = pad.kind == Json::Number ? pad.number : 0.0;
        start_ = model["grasp"]["object_pose"].nums("grasp.object_pose", 3);
        const Json& traj = s["trajectory"];
        goal_ = traj["goal"].nums("trajectory.goal", 3);
        t0_ = traj["start"].num("trajectory.start");
        duration_ = traj["duration"].num("trajectory.duration");
        v_id_ = s["force"]["V_Id"].nums("force.V_Id", 1)[0];
        dt_ = setup.dt;
    }

    void reset() { int_f_ = 0.0; }

    void step(double t, const double* x, const double* v, const double* f, double* tau) {
        const int n1 = arm_[0].n, n = n1 + arm_[1].n, off[2] = {0, n1};
        const double* phi = x + n;
        const double* phid = v + n;
        const double cs = std::cos(phi[2]), sn = std::sin(phi[2]);
        Arm::Chain ch[2];
        std::array<std::vector<double>, 2> j[2];
        double pdot[4];
        for (int i = 0; i < 2; ++i) {
            ch[i] = arm_[i].chain(x + off[i]);
            j[i] = arm_[i].jacobian(ch[i]);
            for (int r = 0; r < 2; ++r) {
                pdot[2 * i + r] = 0.0;
                for (int k = 0; k < arm_[i].n; ++k) pdot[2 * i + r] += j[i][r][k] * v[off[i] + k];
            }
        }
        // the grasp (eqs. 3-5): r_i, W^+ = W^T (W W^T)^-1, B = [c, s, -c, -s]
        const double r[2][2] = {{-a_ * cs, -a_ * sn}, {a_ * cs, a_ * sn}};
        const double w[3][4] = {{1, 0, 1, 0}, {0, 1, 0, 1}, {-r[0][1], r[0][0], -r[1][1], r[1][0]}};
        double g[3][3], gi[3][3], wp[4][3];
        for (int a = 0; a < 3; ++a)
            for (int b = 0; b < 3; ++b) {
                g[a][b] = 0.0;
                for (int k = 0; k < 4; ++k) g[a][b] += w[a][k] * w[b][k];
            }
        const double det = g[0][0] * (g[1][1] * g[2][2] - g[1][2] * g[2][1]) -
                           g[0][1] * (g[1][0] * g[2][2] - g[1][2] * g[2][0]) +
                           g[0][2] * (g[1][0] * g[2][1] - g[1][1] * g[2][0]);
        for (int a = 0; a < 3; ++a)
            for (int b = 0; b < 3; ++b) {
                const int a1 = (b + 1) % 3, a2 = (b + 2) % 3, b1 = (a + 1) % 3, b2 = (a + 2) % 3;
                gi[a][b] = (g[a1][b1] * g[a2][b2] - g[a1][b2] * g[a2][b1]) / det;
            }
        for (int k = 0; k < 4; ++k)
            for (int b = 0; b < 3; ++b) {
                wp[k][b] = 0.0;
                for (int a = 0; a < 3; ++a) wp[k][b] += w[a][k] * gi[a][b];
            }
        const double bvec[4] = {cs, sn, -cs, -sn};
        // the pose loop on the object's rate as the tips see it, (W^+)^T p_dot
        double pose_d[3], vel_d[3], acc_d[3], acc[3];
        reference(t, pose_d, vel_d, acc_d);
        for (int k = 0; k < 3; ++k) {
            double tips = 0.0;
            for (int c = 0; c < 4; ++c) tips += wp[c][k] * pdot[c];
            double e = pose_d[k] - phi[k];
            if (k == 2) e = std::fmod(std::fmod(e + kPi, 2.0 * kPi) + 2.0 * kPi, 2.0 * kPi) - kPi;
            acc[k] = acc_d[k] + K_d * (vel_d[k] - tips) + K_p * e;
        }
        // the squeeze: V_I = (B^T B)^-1 B^T F, PI toward V_Id
        double bf = 0.0, bp = 0.0;
        for (int k = 0; k < 4; ++k) {
            bf += bvec[k] * f[k];
            bp += bvec[k] * pdot[k];
        }
        const double err = v_id_ - bf / 2.0;
        int_f_ += err * dt_;
        const double v_cmd = v_id_ + K_fp * err + K_fi * int_f_;
        const double wrench[3] = {mass_ * acc[0], mass_ * acc[1], inertia_ * acc[2]};
        double f_obj[4], pdd[4];
        for (int k = 0; k < 4; ++k) {
            f_obj[k] = bvec[k] * v_cmd;
            for (int b = 0; b < 3; ++b) f_obj[k] += wp[k][b] * wrench[b];
        }
        // the contacts' accelerations J_o acc + J_o_dot phi_dot (eq. 10), the squeeze rate damped
        for (int i = 0; i < 2; ++i) {
            pdd[2 * i] = acc[0] - r[i][1] * acc[2] - phid[2] * r[i][0] * phid[2];
            pdd[2 * i + 1] = acc[1] + r[i][0] * acc[2] - phid[2] * r[i][1] * phid[2];
        }
        for (int k = 0; k < 4; ++k) pdd[k] -= K_squeeze * bvec[k] * (bp / 2.0);
        for (int i = 0; i < 2; ++i) {
            const Arm& arm = arm_[i];
            const double* qdi = v + off[i];
            const int na = arm.n;
            // J^+ = J^T (J J^T)^-1
            double g00 = 0, g01 = 0, g11 = 0;
            for (int k = 0; k < na; ++k) {
                g00 += j[i][0][k] * j[i][0][k];
                g01 += j[i][0][k] * j[i][1][k];
                g11 += j[i][1][k] * j[i][1][k];
            }
            const double dj = g00 * g11 - g01 * g01;
            std::vector<Vec2> jp(na);
            for (int k = 0; k < na; ++k)
                jp[k] = {(j[i][0][k] * g11 - j[i][1][k] * g01) / dj, (j[i][1][k] * g00 - j[i][0][k] * g01) / dj};
            const Vec2 jdq = arm.jdot_qdot(ch[i], qdi);
            const Vec2 rhs{pdd[2 * i] - jdq[0], pdd[2 * i + 1] - jdq[1]};
            std::vector<double> qdd(na), damp(na);
            Vec2 jd{0.0, 0.0};
            for (int k = 0; k < na; ++k) {
                qdd[k] = jp[k][0] * rhs[0] + jp[k][1] * rhs[1];
                damp[k] = K_null * qdi[k];
                jd[0] += j[i][0][k] * damp[k];
                jd[1] += j[i][1][k] * damp[k];
            }
            // minus (I - J^+ J) K_null q_dot
            for (int k = 0; k < na; ++k) qdd[k] -= damp[k] - (jp[k][0] * jd[0] + jp[k][1] * jd[1]);
            const auto M = arm.mass_matrix(ch[i], pad_);
            const auto h = arm.bias(ch[i], qdi, pad_);
            for (int k = 0; k < na; ++k) {
                double s = h[k] + j[i][0][k] * f_obj[2 * i] + j[i][1][k] * f_obj[2 * i + 1];
                for (int c = 0; c < na; ++c) s += M[k * na + c] * qdd[c];
                tau[off[i] + k] = s;
            }
        }
    }

  private:
    Arm arm_[2];
    double mass_ = 0, inertia_ = 0, a_ = 0, pad_ = 0;
    std::vector<double> start_, goal_;
    double t0_ = 0, duration_ = 1, v_id_ = 0, dt_ = 0, int_f_ = 0;

    // the object's quintic rest-to-rest motion
    void reference(double t, double* pose, double* vel, double* acc) const {
        double tau = (t - t0_) / duration_;
        tau = tau < 0.0 ? 0.0 : tau > 1.0 ? 1.0 : tau;
        const bool inside = t > t0_ && t < t0_ + duration_;
        const double s = tau * tau * tau * (10.0 + tau * (-15.0 + 6.0 * tau));
        const double sd = inside ? 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / duration_ : 0.0;
        const double sdd = inside ? 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (duration_ * duration_) : 0.0;
        for (int k = 0; k < 3; ++k) {
            const double d = goal_[k] - start_[k];
            pose[k] = start_[k] + d * s;
            vel[k] = d * sd;
            acc[k] = d * sdd;
        }
    }
};

// Exceptions become an error code and the message (they never cross the ABI).
template <class F>
int guarded(char* err, size_t len, F&& f) {
    try {
        f();
        return 0;
    } catch (const std::exception& e) {
        std::snprintf(err, len, "%s", e.what());
    } catch (...) {
        std::snprintf(err, len, "unknown C++ exception");
    }
    return 1;
}

}  // namespace

// The ABI's entry points (C linkage, internal to this library).
extern "C" {

static void* pd_create(const dualarm_setup* setup, char* err, size_t len) {
    PdInternalForce* c = nullptr;
    guarded(err, len, [&] { c = new PdInternalForce(*setup); });
    return c;
}

static int pd_reset(void* ctl, char* err, size_t len) {
    return guarded(err, len, [&] { static_cast<PdInternalForce*>(ctl)->reset(); });
}

static int pd_step(void* ctl, double t, const double* x, const double* v, const double* f, double* tau,
                   char* err, size_t len) {
    return guarded(err, len, [&] { static_cast<PdInternalForce*>(ctl)->step(t, x, v, f, tau); });
}

static void pd_destroy(void* ctl) { delete static_cast<PdInternalForce*>(ctl); }

static const dualarm_controller_api kApi = {DUALARM_CONTROLLER_ABI, 0, pd_create, pd_reset, pd_step, pd_destroy};

const dualarm_controller_api* dualarm_controller(void) { return &kApi; }

}  // extern "C"
