// Times Pinocchio's rnea, computeRNEADerivatives and ComputeRNEASecondOrderDerivatives (the full
// second-order tensors) over the states of a binary file, looping in C++ as Pinocchio's own
// benchmarks do; built and run by benchmarks/pinocchio_cpp.py.
//
//   timer MODEL.txt STATES.bin REPEATS  ->  one JSON line: seconds per state of each call, one
//   number per repeat (after a warm-up loop), and the first state's torques (the caller checks them).
//
// STATES.bin: int32 N, then N q vectors, N qd vectors, N qdd vectors (float64, nv each).
#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/rnea-derivatives.hpp>
#include <pinocchio/algorithm/rnea-second-order-derivatives.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/serialization.hpp>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <vector>

int main(int argc, char** argv) {
  if (argc < 4) { std::fprintf(stderr, "usage: timer MODEL.txt STATES.bin REPEATS\n"); return 2; }
  pinocchio::Model model;
  model.loadFromText(argv[1]);
  pinocchio::Data data(model);
  std::ifstream in(argv[2], std::ios::binary);
  int N = 0;
  in.read(reinterpret_cast<char*>(&N), sizeof(int));
  const int n = model.nv;
  std::vector<Eigen::VectorXd> q(N, Eigen::VectorXd(n)), v(N, Eigen::VectorXd(n)), a(N, Eigen::VectorXd(n));
  for (int k = 0; k < N; ++k) in.read(reinterpret_cast<char*>(q[k].data()), n * sizeof(double));
  for (int k = 0; k < N; ++k) in.read(reinterpret_cast<char*>(v[k].data()), n * sizeof(double));
  for (int k = 0; k < N; ++k) in.read(reinterpret_cast<char*>(a[k].data()), n * sizeof(double));
  const int repeats = std::atoi(argv[3]);
  Eigen::Tensor<double, 3> d2q(n, n, n), d2v(n, n, n), d2qv(n, n, n), d2aq(n, n, n);
  double sink = 0;
  auto time = [&](const char* name, auto&& call) {
    for (int k = 0; k < N; ++k) call(k);  // warm-up
    std::printf("\"%s\": [", name);
    for (int r = 0; r < repeats; ++r) {
      auto t0 = std::chrono::steady_clock::now();
      for (int k = 0; k < N; ++k) call(k);
      double t = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() / N;
      std::printf(r ? ", %.6e" : "%.6e", t);
    }
    std::printf("], ");
  };
  std::printf("{\"n\": %d, \"states\": %d, ", n, N);
  time("rnea", [&](int k) { sink += pinocchio::rnea(model, data, q[k], v[k], a[k])[0]; });
  time("computeRNEADerivatives", [&](int k) {
    pinocchio::computeRNEADerivatives(model, data, q[k], v[k], a[k]);
    sink += data.dtau_dq(0, 0);
  });
  time("ComputeRNEASecondOrderDerivatives", [&](int k) {
    pinocchio::ComputeRNEASecondOrderDerivatives(model, data, q[k], v[k], a[k], d2q, d2v, d2qv, d2aq);
    sink += d2q(0, 0, 0);
  });
  pinocchio::rnea(model, data, q[0], v[0], a[0]);  // the first state's torques, for the check
  std::printf("\"tau0\": [");
  for (int i = 0; i < n; ++i) std::printf(i ? ", %.17g" : "%.17g", data.tau[i]);
  std::printf("], \"sink\": %g}\n", sink == 0.123456789 ? 1.0 : 0.0);
  return 0;
}
