// pd_controller.cpp: the Python examples' controllers in C++17, as one compiled controller
// library (the C ABI of include/dualarm_controller.h) for planar and 3-D scenarios, one file.
//
// A planar scenario gets examples/pd_controller.py's PDInternalForce: computed-torque PD on the
// object pose, a PI loop on the internal (squeeze) force, damping of the squeeze rate, for the
// point grasp; the arms' dynamics (M q_dd + h, eq. 1) compensated and joint damping in each
// arm's null space; the model from the scenario the host hands over (JSON, its model inline).
// A 3-D scene gets examples/spatial_pd_controller.py's SpatialPD (the same loops in SE(3),
// the object's load fed forward through W^+), each arm's M, h, passive forces, J and
// J_dot q_dot from MuJoCo's C API on the arm's own file (the scene's arm files come resolved).
// Exceptions never cross the ABI: each entry point turns them into the error code and message
// the header asks for. Built with -DFLIP_FORCE_SIGN both read the hands' forces with the wrong
// sign (a planted error).
//
//   cmake -S examples/cpp_controller -B build && cmake --build build
//   (or: MJ=$(python -c "import mujoco, os; print(os.path.dirname(mujoco.__file__))");
//        c++ -std=c++17 -O2 -shared -fPIC -Iinclude -I$MJ/include
//        examples/cpp_controller/pd_controller.cpp -o libpd_controller_cpp.so
//        -L$MJ -l:libmujoco.so.4.0.1 -Wl,-rpath,$MJ)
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

#include <mujoco/mujoco.h>

#include "dualarm_controller.h"

namespace {

constexpr double kPi = 3.14159265358979323846;
// built with -DFLIP_FORCE_SIGN the controllers read the hands' forces with the wrong sign (a
// planted error the gate must catch)
#ifdef FLIP_FORCE_SIGN
constexpr double kForceSign = -1.0;
#else
constexpr double kForceSign = 1.0;
#endif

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

// ---- the controllers ------------------------------------------------------------------------

// What the ABI's entry points drive: a planar or a 3-D controller.
class Controller {
  public:
    virtual ~Controller() = default;
    virtual void reset() = 0;
    virtual void step(double t, const double* x, const double* v, const double* f, double* tau) = 0;
};

class PdInternalForce final : public Controller {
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

    void reset() override { int_f_ = 0.0; }

    void step(double t, const double* x, const double* v, const double* f, double* tau) override {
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
            bf += kForceSign * bvec[k] * f[k];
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

// ---- in 3-D: small algebra on 3-vectors and row-major 3 x 3 matrices ------------------------

using V3 = std::array<double, 3>;
using M3 = std::array<double, 9>;

V3 operator+(V3 a, const V3& b) { return {a[0] + b[0], a[1] + b[1], a[2] + b[2]}; }
V3 operator-(V3 a, const V3& b) { return {a[0] - b[0], a[1] - b[1], a[2] - b[2]}; }
V3 operator*(double s, const V3& a) { return {s * a[0], s * a[1], s * a[2]}; }
double dot(const V3& a, const V3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
V3 cross(const V3& a, const V3& b) {
    return {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
}
V3 operator*(const M3& m, const V3& v) {
    return {m[0] * v[0] + m[1] * v[1] + m[2] * v[2], m[3] * v[0] + m[4] * v[1] + m[5] * v[2],
            m[6] * v[0] + m[7] * v[1] + m[8] * v[2]};
}
M3 operator*(const M3& a, const M3& b) {
    M3 r{};
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) r[3 * i + j] = a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j];
    return r;
}
M3 transposed(const M3& a) { return {a[0], a[3], a[6], a[1], a[4], a[7], a[2], a[5], a[8]}; }
M3 skew(const V3& a) { return {0, -a[2], a[1], a[2], 0, -a[0], -a[1], a[0], 0}; }
M3 eye(double s = 1.0) { return {s, 0, 0, 0, s, 0, 0, 0, s}; }

// rotation matrix of the unit quaternion (w, x, y, z)
M3 quat_matrix(const double* q) {
    const double w = q[0], x = q[1], y = q[2], z = q[3];
    return {1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z),     1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y),     2 * (y * z + w * x),     1 - 2 * (x * x + y * y)};
}

// rotation matrix of a rotation vector (Rodrigues), and back
M3 expmap(const V3& r) {
    const double th = std::sqrt(dot(r, r));
    M3 out = eye();
    if (th < 1e-12) {
        const M3 k = skew(r);
        for (int i = 0; i < 9; ++i) out[i] += k[i];
        return out;
    }
    const M3 k = skew((1.0 / th) * r), kk = k * k;
    for (int i = 0; i < 9; ++i) out[i] += std::sin(th) * k[i] + (1.0 - std::cos(th)) * kk[i];
    return out;
}

V3 logmap(const M3& r) {
    const double c = std::min(1.0, std::max(-1.0, (r[0] + r[4] + r[8] - 1.0) / 2.0));
    const double th = std::acos(c);
    const V3 v{(r[7] - r[5]) / 2.0, (r[2] - r[6]) / 2.0, (r[3] - r[1]) / 2.0};
    return th < 1e-9 ? v : (th / std::sin(th)) * v;
}

// |p|^2 I - p p^T: the parallel-axis term of a unit mass at p
M3 shift(const V3& p) {
    M3 r{};
    for (int i = 0; i < 3; ++i)
        for (int j = 0; j < 3; ++j) r[3 * i + j] = (i == j) * dot(p, p) - p[i] * p[j];
    return r;
}

// the inverse of a 3 x 3 matrix by cofactors
M3 inverse(const M3& g) {
    const double det = g[0] * (g[4] * g[8] - g[5] * g[7]) - g[1] * (g[3] * g[8] - g[5] * g[6]) +
                       g[2] * (g[3] * g[7] - g[4] * g[6]);
    M3 r{};
    for (int a = 0; a < 3; ++a)
        for (int b = 0; b < 3; ++b) {
            const int r1 = (b + 1) % 3, r2 = (b + 2) % 3, c1 = (a + 1) % 3, c2 = (a + 2) % 3;
            r[3 * a + b] = (g[3 * r1 + c1] * g[3 * r2 + c2] - g[3 * r1 + c2] * g[3 * r2 + c1]) / det;
        }
    return r;
}

// The pseudo-inverse of a 6 x 6 matrix (row-major) from the Jacobi eigen-decomposition of
// a^T a; eigenvalues below 1e-12 x the largest (singular values below 1e-6 x the largest:
// round-off of a zero one, the grasp's squeeze direction) are left out.
std::array<double, 36> pinv6(const std::array<double, 36>& a) {
    std::array<double, 36> s{}, v{}, out{};
    for (int i = 0; i < 6; ++i)
        for (int j = 0; j < 6; ++j) {
            for (int k = 0; k < 6; ++k) s[6 * i + j] += a[6 * k + i] * a[6 * k + j];
            v[6 * i + j] = i == j;
        }
    for (int sweep = 0; sweep < 100; ++sweep) {
        double off = 0.0;
        for (int p = 0; p < 6; ++p)
            for (int q = p + 1; q < 6; ++q) off += s[6 * p + q] * s[6 * p + q];
        if (off < 1e-30) break;
        for (int p = 0; p < 6; ++p)
            for (int q = p + 1; q < 6; ++q) {
                if (std::fabs(s[6 * p + q]) < 1e-300) continue;
                const double th = (s[6 * q + q] - s[6 * p + p]) / (2.0 * s[6 * p + q]);
                const double t = (th >= 0 ? 1.0 : -1.0) / (std::fabs(th) + std::sqrt(th * th + 1.0));
                const double c = 1.0 / std::sqrt(t * t + 1.0), sn = t * c;
                for (int k = 0; k < 6; ++k) {
                    const double kp = s[6 * k + p], kq = s[6 * k + q];
                    s[6 * k + p] = c * kp - sn * kq;
                    s[6 * k + q] = sn * kp + c * kq;
                }
                for (int k = 0; k < 6; ++k) {
                    const double pk = s[6 * p + k], qk = s[6 * q + k];
                    s[6 * p + k] = c * pk - sn * qk;
                    s[6 * q + k] = sn * pk + c * qk;
                }
                for (int k = 0; k < 6; ++k) {
                    const double kp = v[6 * k + p], kq = v[6 * k + q];
                    v[6 * k + p] = c * kp - sn * kq;
                    v[6 * k + q] = sn * kp + c * kq;
                }
            }
    }
    double lmax = 0.0;
    for (int i = 0; i < 6; ++i) lmax = std::max(lmax, s[7 * i]);
    std::array<double, 36> b{};
    for (int i = 0; i < 6; ++i)
        for (int j = 0; j < 6; ++j)
            for (int k = 0; k < 6; ++k)
                if (s[7 * k] > 1e-12 * lmax) b[6 * i + j] += v[6 * i + k] * v[6 * j + k] / s[7 * k];
    for (int i = 0; i < 6; ++i)
        for (int j = 0; j < 6; ++j)
            for (int k = 0; k < 6; ++k) out[6 * i + j] += b[6 * i + k] * a[6 * j + k];
    return out;
}

// rest-to-rest quintic 0 -> 1 over [t0, t1]: value, rate, acceleration
V3 quintic(double t, double t0, double t1) {
    if (t1 <= t0) return {t >= t1 ? 1.0 : 0.0, 0.0, 0.0};
    const double T = t1 - t0, u = std::min(1.0, std::max(0.0, (t - t0) / T));
    return {u * u * u * (10 - 15 * u + 6 * u * u), 30 * u * u * (1 - u) * (1 - u) / T,
            60 * u * (1 - u) * (1 - 2 * u) / (T * T)};
}

V3 v3(const Json& j, const char* what) {
    const auto v = j.nums(what, 3);
    return {v[0], v[1], v[2]};
}

// One arm of a 3-D scene: its own file compiled by MuJoCo (the model library), placed at its base.
class MujocoArm {
  public:
    MujocoArm(const Json& a, unsigned joints, const V3& gravity) {
        const Json& file = a["file"];
        const Json& hand = a["hand"];
        if (file.kind != Json::String || hand.kind != Json::String)
            throw std::runtime_error("arms[]: file and hand needed");
        char why[500] = "";
        m_ = mj_loadXML(file.text.c_str(), nullptr, why, sizeof why);
        if (!m_) throw std::runtime_error(file.text + ": " + why);
        d_ = mj_makeData(m_);
        n = static_cast<int>(joints);
        if (m_->nv != n || m_->nq != n)
            throw std::runtime_error(file.text + ": the file must hold the arm alone (" + std::to_string(n) + " joints)");
        site_ = mj_name2id(m_, mjOBJ_SITE, hand.text.c_str());
        body_ = site_ >= 0 ? m_->site_bodyid[site_] : mj_name2id(m_, mjOBJ_BODY, hand.text.c_str());
        if (body_ < 0) throw std::runtime_error(file.text + ": no site or body " + hand.text);
        const double one[4] = {1, 0, 0, 0};
        const Json& q = a["base_quat"];
        base_ = q.kind == Json::Null ? quat_matrix(one) : quat_matrix(q.nums("base_quat", 4).data());
        const V3 g = transposed(base_) * gravity;  // the world's gravity in the arm's base frame
        for (int k = 0; k < 3; ++k) m_->opt.gravity[k] = g[k];
        jd_.resize(6 * n);
    }
    ~MujocoArm() {
        if (d_) mj_deleteData(d_);
        if (m_) mj_deleteModel(m_);
    }
    MujocoArm(const MujocoArm&) = delete;
    MujocoArm& operator=(const MujocoArm&) = delete;

    int n = 0;
    // world frame: the hand's position Jacobian (3 x n), J_dot q_dot (3); M with armature, the
    // bias h with gravity and the passive forces (n x n, n, n)
    std::vector<double> j, M, h, passive;
    V3 jdq{};

    void terms(const double* q, const double* qd) {
        for (int k = 0; k < n; ++k) {
            d_->qpos[k] = q[k];
            d_->qvel[k] = qd[k];
        }
        mj_kinematics(m_, d_);
        mj_comPos(m_, d_);
        mj_makeM(m_, d_);
        M.resize(n * n);
        mj_fullM(m_, d_, M.data());
        mj_comVel(m_, d_);
        h.resize(n);
        mj_rne(m_, d_, 0, h.data());
        mj_passive(m_, d_);
        passive.assign(d_->qfrc_passive, d_->qfrc_passive + n);
        std::vector<double> jl(3 * n);
        const double* point;
        if (site_ >= 0) {
            mj_jacSite(m_, d_, jl.data(), nullptr, site_);
            point = d_->site_xpos + 3 * site_;
        } else {
            mj_jacBody(m_, d_, jl.data(), nullptr, body_);
            point = d_->xpos + 3 * body_;
        }
        mj_jacDot(m_, d_, jd_.data(), nullptr, point, body_);
        V3 al{};
        for (int r = 0; r < 3; ++r)
            for (int k = 0; k < n; ++k) al[r] += jd_[r * n + k] * qd[k];
        jdq = base_ * al;
        j.resize(3 * n);
        for (int k = 0; k < n; ++k) {
            const V3 w = base_ * V3{jl[k], jl[n + k], jl[2 * n + k]};
            for (int r = 0; r < 3; ++r) j[r * n + k] = w[r];
        }
    }

  private:
    mjModel* m_ = nullptr;
    mjData* d_ = nullptr;
    int site_ = -1, body_ = -1;
    M3 base_{};
    std::vector<double> jd_;
};

class SpatialPd final : public Controller {
  public:
    static constexpr double K_p = 100.0, K_d = 20.0;  // object pose PD, 1/s^2 and 1/s
    static constexpr double K_fp = 0.5, K_fi = 5.0;   // squeeze PI, 1 and 1/s
    static constexpr double K_squeeze = 10.0;         // damping of the squeeze rate, 1/s
    static constexpr double K_null = 10.0;            // joint damping in the null space, 1/s

    explicit SpatialPd(const dualarm_setup& setup) {
        if (setup.abi != DUALARM_CONTROLLER_ABI || setup.arms != 2 || setup.grasp != DUALARM_GRASP_POINT ||
            !setup.scene_json)
            throw std::runtime_error("written for a 3-D scene of two arms and a point grasp (ABI 1)");
        const Json scene = Parser(setup.scene_json).value();
        const Json s = Parser(setup.scenario_json).value();
        const Json& obj = scene["object"];
        const Json& grasp = scene["grasp"];
        g_ = scene["gravity"].kind == Json::Null ? V3{0, 0, -9.81} : v3(scene["gravity"], "gravity");
        const double m = obj["mass"].num("object.mass");
        const double pm = grasp["pad"]["mass"].num("grasp.pad.mass");
        const double pi = grasp["pad"]["inertia"].num("grasp.pad.inertia");
        M3 inertia{};
        if (obj["box"].kind != Json::Null) {
            const V3 b = v3(obj["box"], "object.box");
            inertia = {m * (b[1] * b[1] + b[2] * b[2]) / 12, 0, 0, 0, m * (b[0] * b[0] + b[2] * b[2]) / 12, 0,
                       0, 0, m * (b[0] * b[0] + b[1] * b[1]) / 12};
        } else {
            for (int i = 0; i < 3; ++i) {
                const V3 row = v3(obj["inertia"].items.at(i), "object.inertia");
                for (int k = 0; k < 3; ++k) inertia[3 * i + k] = row[k];
            }
        }
        p0_ = v3(obj["pos"], "object.pos");
        const double one[4] = {1, 0, 0, 0};
        r0_ = obj["quat"].kind == Json::Null ? quat_matrix(one) : quat_matrix(obj["quat"].nums("object.quat", 4).data());
        // the object with its pads (they ride on it) as one body: mass, centre of mass, inertia
        for (int i = 0; i < 2; ++i) d_[i] = v3(grasp["hands"].items.at(i)["pos"], "grasp.hands[].pos");
        mass_ = m + 2 * pm;
        com_ = (1.0 / mass_) * (pm * d_[0] + pm * d_[1]);
        const M3 sh = shift(-1.0 * com_);
        for (int k = 0; k < 9; ++k) inertia_[k] = inertia[k] + m * sh[k];
        for (int i = 0; i < 2; ++i) {
            const M3 si = shift(d_[i] - com_);
            for (int k = 0; k < 9; ++k) inertia_[k] += eye(pi)[k] + pm * si[k];
        }
        const Json& traj = s["trajectory"];
        lift_ = v3(traj["lift"], "trajectory.lift");
        turn_ = v3(traj["turn"], "trajectory.turn");
        t0_ = traj["start"].num("trajectory.start");
        t1_ = traj["end"].num("trajectory.end");
        setpoint_ = s["internal"]["setpoint"].nums("internal.setpoint", 1)[0];
        ramp_ = s["internal"]["ramp"].num("internal.ramp");
        dt_ = setup.dt;
        const Json& arms = scene["arms"];
        if (arms.kind != Json::Array || arms.items.size() != 2) throw std::runtime_error("scene: two arms needed");
        for (int i = 0; i < 2; ++i) arm_[i] = std::make_unique<MujocoArm>(arms.items[i], setup.joints[i], g_);
    }

    void reset() override { int_f_ = 0.0; }

    void step(double t, const double* x, const double* v, const double* f, double* tau) override {
        const int n1 = arm_[0]->n, n = n1 + arm_[1]->n, off[2] = {0, n1};
        const M3 r = quat_matrix(x + n + 3), rt = transposed(r);
        const V3 p{x[n], x[n + 1], x[n + 2]}, vel{v[n], v[n + 1], v[n + 2]}, om{v[n + 3], v[n + 4], v[n + 5]};
        // the reference pose, twist and acceleration of the object frame
        const V3 s = quintic(t, t0_, t1_);
        const V3 p_d = p0_ + s[0] * lift_, v_d = s[1] * lift_, a_d = s[2] * lift_;
        const M3 r_d = expmap(s[0] * turn_) * r0_;
        const V3 w_d = s[1] * turn_, al_d = s[2] * turn_;
        const V3 acc = a_d + K_d * (v_d - vel) + K_p * (p_d - p);
        const V3 alpha = al_d + K_d * (w_d - om) + K_p * logmap(r_d * rt);
        // the wrench the hands must apply about the object frame's origin (Newton-Euler at c)
        const V3 c = r * com_;
        const V3 a_c = acc + cross(alpha, c) + cross(om, cross(om, c));
        const M3 i_w = r * inertia_ * rt;
        const V3 force = mass_ * (a_c - g_);
        const V3 moment = i_w * alpha + cross(om, i_w * om) + cross(c, force);
        // the grasp: W (6 x 6) and the squeeze direction e (hand 1 toward hand 2)
        const V3 ri[2] = {r * d_[0], r * d_[1]};
        std::array<double, 36> w{};
        for (int i = 0; i < 2; ++i) {
            const M3 sk = skew(ri[i]);
            for (int a = 0; a < 3; ++a) {
                w[6 * a + 3 * i + a] = 1.0;
                for (int b = 0; b < 3; ++b) w[6 * (3 + a) + 3 * i + b] = sk[3 * a + b];
            }
        }
        const auto wp = pinv6(w);
        V3 e = ri[1] - ri[0];
        e = (1.0 / std::sqrt(dot(e, e))) * e;
        const double b[6] = {e[0] / std::sqrt(2.0), e[1] / std::sqrt(2.0), e[2] / std::sqrt(2.0),
                             -e[0] / std::sqrt(2.0), -e[1] / std::sqrt(2.0), -e[2] / std::sqrt(2.0)};
        // the squeeze: measured, PI toward the ramped setpoint (f_1 = c e, f_2 = -c e)
        const double v_id = setpoint_ * quintic(t, 0.0, ramp_)[0];
        const double v_i = kForceSign * (dot(e, {f[0], f[1], f[2]}) - dot(e, {f[3], f[4], f[5]})) / 2.0;
        const double err = v_id - v_i;
        int_f_ += err * dt_;
        const double v_cmd = v_id + K_fp * err + K_fi * int_f_;
        const double wrench[6] = {force[0], force[1], force[2], moment[0], moment[1], moment[2]};
        double fh[6];
        for (int k = 0; k < 6; ++k) {
            fh[k] = (k < 3 ? e[k] : -e[k - 3]) * v_cmd;
            for (int l = 0; l < 6; ++l) fh[k] += wp[6 * k + l] * wrench[l];
        }
        // each hand's acceleration as a point of the object, with the squeeze rate damped
        double bp = 0.0;
        for (int i = 0; i < 2; ++i) {
            MujocoArm& a = *arm_[i];
            a.terms(x + off[i], v + off[i]);
            for (int r3 = 0; r3 < 3; ++r3)
                for (int k = 0; k < a.n; ++k) bp += b[3 * i + r3] * a.j[r3 * a.n + k] * v[off[i] + k];
        }
        for (int i = 0; i < 2; ++i) {
            const MujocoArm& a = *arm_[i];
            const int na = a.n;
            const double* qdi = v + off[i];
            const V3 acc_h = acc + cross(alpha, ri[i]) + cross(om, cross(om, ri[i]));
            V3 target{};
            for (int k = 0; k < 3; ++k) target[k] = acc_h[k] - K_squeeze * b[3 * i + k] * bp - a.jdq[k];
            // J^+ = J^T (J J^T)^-1
            M3 g{};
            for (int r1 = 0; r1 < 3; ++r1)
                for (int c1 = 0; c1 < 3; ++c1)
                    for (int k = 0; k < na; ++k) g[3 * r1 + c1] += a.j[r1 * na + k] * a.j[c1 * na + k];
            const M3 gi = inverse(g);
            std::vector<V3> jp(na);
            for (int k = 0; k < na; ++k)
                for (int c1 = 0; c1 < 3; ++c1)
                    for (int r1 = 0; r1 < 3; ++r1) jp[k][c1] += a.j[r1 * na + k] * gi[3 * r1 + c1];
            std::vector<double> qdd(na), damp(na);
            V3 jd{};
            for (int k = 0; k < na; ++k) {
                qdd[k] = dot(jp[k], target);
                damp[k] = K_null * qdi[k];
                for (int r1 = 0; r1 < 3; ++r1) jd[r1] += a.j[r1 * na + k] * damp[k];
            }
            // minus (I - J^+ J) K_null q_dot
            for (int k = 0; k < na; ++k) qdd[k] -= damp[k] - dot(jp[k], jd);
            for (int k = 0; k < na; ++k) {
                double sum = a.h[k] - a.passive[k];
                for (int r1 = 0; r1 < 3; ++r1) sum += a.j[r1 * na + k] * fh[3 * i + r1];
                for (int l = 0; l < na; ++l) sum += a.M[k * na + l] * qdd[l];
                tau[off[i] + k] = sum;
            }
        }
    }

  private:
    std::unique_ptr<MujocoArm> arm_[2];
    double mass_ = 0, t0_ = 0, t1_ = 0, setpoint_ = 0, ramp_ = 0, dt_ = 0, int_f_ = 0;
    V3 com_{}, d_[2]{}, p0_{}, g_{}, lift_{}, turn_{};
    M3 inertia_{}, r0_{};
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
    Controller* c = nullptr;
    guarded(err, len, [&] {
        if (setup->dim == 3)
            c = new SpatialPd(*setup);
        else
            c = new PdInternalForce(*setup);
    });
    return c;
}

static int pd_reset(void* ctl, char* err, size_t len) {
    return guarded(err, len, [&] { static_cast<Controller*>(ctl)->reset(); });
}

static int pd_step(void* ctl, double t, const double* x, const double* v, const double* f, double* tau,
                   char* err, size_t len) {
    return guarded(err, len, [&] { static_cast<Controller*>(ctl)->step(t, x, v, f, tau); });
}

static void pd_destroy(void* ctl) { delete static_cast<Controller*>(ctl); }

// no diagnostics of its own to record (the last two entries)
static const dualarm_controller_api kApi = {DUALARM_CONTROLLER_ABI, 0,       pd_create, pd_reset,
                                            pd_step,                pd_destroy, nullptr,   nullptr};

const dualarm_controller_api* dualarm_controller(void) { return &kApi; }

}  // extern "C"
