#include "services/common/metrics/metrics.h"

#include <exception>
#include <memory>
#include <mutex>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "prometheus/counter.h"
#include "prometheus/exposer.h"
#include "prometheus/gauge.h"
#include "prometheus/histogram.h"
#include "prometheus/registry.h"
#include "prometheus/text_serializer.h"
#include "spdlog/spdlog.h"

namespace clasp::metrics {
namespace {

// Leaked on purpose: metrics may be recorded from threads and static destructors that run
// after main() returns, and handles point into the registry.
std::shared_ptr<prometheus::Registry>& ProcessRegistry() {
  static auto* registry =
      new std::shared_ptr<prometheus::Registry>(std::make_shared<prometheus::Registry>());
  return *registry;
}

std::mutex& ExposerMutex() {
  static auto* mu = new std::mutex;
  return *mu;
}
prometheus::Exposer* g_exposer = nullptr;  // guarded by ExposerMutex(); leaked like the registry
int g_exposer_port = 0;                    // guarded by ExposerMutex()

// prometheus-cpp reports bad names and type clashes by throwing; no exception leaves here.
template <typename T, typename Build>
T* AddSeries(const std::string& name, const Labels& labels, Build&& build) {
  try {
    return build();
  } catch (const std::exception& e) {
    spdlog::error("metric {} ({} labels) not recorded: {}", name, labels.size(), e.what());
    return nullptr;
  }
}

}  // namespace

void Counter::Increment(double by) const {
  if (impl_ != nullptr && by >= 0.0) impl_->Increment(by);
}

void Gauge::Set(double value) const {
  if (impl_ != nullptr) impl_->Set(value);
}
void Gauge::Increment(double by) const {
  if (impl_ != nullptr) impl_->Increment(by);
}
void Gauge::Decrement(double by) const {
  if (impl_ != nullptr) impl_->Decrement(by);
}

void Histogram::Observe(double value) const {
  if (impl_ != nullptr) impl_->Observe(value);
}

Counter GetCounter(const std::string& name, const std::string& help, const Labels& labels) {
  return Counter(AddSeries<prometheus::Counter>(name, labels, [&] {
    return &prometheus::BuildCounter()
                .Name(name)
                .Help(help)
                .Register(*ProcessRegistry())
                .Add(labels);
  }));
}

Gauge GetGauge(const std::string& name, const std::string& help, const Labels& labels) {
  return Gauge(AddSeries<prometheus::Gauge>(name, labels, [&] {
    return &prometheus::BuildGauge().Name(name).Help(help).Register(*ProcessRegistry()).Add(labels);
  }));
}

Histogram GetHistogram(const std::string& name, const std::string& help,
                       const std::vector<double>& bucket_bounds, const Labels& labels) {
  return Histogram(AddSeries<prometheus::Histogram>(name, labels, [&] {
    return &prometheus::BuildHistogram()
                .Name(name)
                .Help(help)
                .Register(*ProcessRegistry())
                .Add(labels, bucket_bounds);
  }));
}

const std::vector<double>& LatencyBuckets_s() {
  static const auto* buckets = new std::vector<double>{
      0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 25, 60, 120};
  return *buckets;
}

std::string CodeLabel(absl::StatusCode code) {
  const std::string name = absl::StatusCodeToString(code);
  return name.empty() ? "UNKNOWN" : name;
}

std::string ExpositionText() {
  return prometheus::TextSerializer().Serialize(ProcessRegistry()->Collect());
}

absl::StatusOr<int> StartExposer(const std::string& host, int port) {
  if (port < 0 || port > 65535) {
    return absl::InvalidArgumentError(absl::StrCat("metrics port must be in 0..65535, got ", port));
  }
  std::lock_guard<std::mutex> lock(ExposerMutex());
  if (g_exposer != nullptr) {
    return absl::FailedPreconditionError(
        absl::StrCat("metrics are already served on port ", g_exposer_port));
  }
  // IPv6 literals need brackets in civetweb's "host:port".
  const bool ipv6 = absl::StrContains(host, ':') && host[0] != '[';
  const std::string address = absl::StrCat(ipv6 ? "[" : "", host, ipv6 ? "]" : "", ":", port);
  try {
    auto exposer = std::make_unique<prometheus::Exposer>(address, /*num_threads=*/2);
    const std::vector<int> ports = exposer->GetListeningPorts();
    if (ports.empty() || ports.front() <= 0) {
      return absl::UnavailableError(absl::StrCat("cannot serve metrics on ", address));
    }
    exposer->RegisterCollectable(ProcessRegistry());
    g_exposer_port = ports.front();
    g_exposer = exposer.release();
  } catch (const std::exception& e) {
    return absl::UnavailableError(absl::StrCat("cannot serve metrics on ", address,
                                               " (address in use or not available): ", e.what()));
  }
  return g_exposer_port;
}

int ExposerPort() {
  std::lock_guard<std::mutex> lock(ExposerMutex());
  return g_exposer_port;
}

}  // namespace clasp::metrics
