// Checks the deployment files against the binaries they run: every YAML document of
// deploy/k8s/ and deploy/docker-compose.yml parses; every container runs the CLASP image,
// an installed binary (CLASP_INSTALLED_BINARIES, the root CMakeLists.txt's install list)
// and only flags that binary accepts (from its --helpfull); the ports declared match the
// --port flags; the probes and healthchecks use gRPC health (a Kubernetes grpc probe or
// clasp-health-probe) on the service's own port; addresses of other services name their
// ports; Kubernetes Services select a workload and target one of its ports.

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/deploy/yaml_subset.h"

namespace clasp::testing {
namespace {

constexpr char kImage[] = "clasp:latest";

std::string SourceDir() {
  const char* dir = std::getenv("CLASP_SOURCE_DIR");
  return dir != nullptr ? dir : CLASP_SOURCE_DIR_DEFAULT;
}

std::string BinDir() {
  const char* dir = std::getenv("CLASP_BIN_DIR");
  return dir != nullptr ? dir : CLASP_BIN_DIR_DEFAULT;
}

std::string ReadFile(const std::string& path) {
  std::ifstream in(path);
  std::stringstream text;
  text << in.rdbuf();
  return text.str();
}

// The flags a binary accepts: every `--name (` of its --helpfull output, cached.
const std::set<std::string>& FlagsOf(const std::string& binary) {
  static std::map<std::string, std::set<std::string>> cache;
  auto [it, inserted] = cache.try_emplace(binary);
  if (!inserted) return it->second;
  const std::string command = BinDir() + "/" + binary + " --helpfull 2>&1";
  std::string output;
  if (FILE* pipe = popen(command.c_str(), "r"); pipe != nullptr) {
    char buffer[4096];
    for (size_t n; (n = fread(buffer, 1, sizeof(buffer), pipe)) > 0;) output.append(buffer, n);
    pclose(pipe);
  }
  static const std::regex flag(R"(--([A-Za-z0-9_]+) \()");
  for (std::sregex_iterator m(output.begin(), output.end(), flag), end; m != end; ++m) {
    it->second.insert((*m)[1].str());
  }
  return it->second;
}

// `${VAR:-default}` as compose reads it with VAR unset: the default.
std::string Interpolate(const std::string& value) {
  static const std::regex var(R"(\$\{[A-Za-z_][A-Za-z0-9_]*:-([^}]*)\})");
  return std::regex_replace(value, var, "$1");
}

// --name=value flags of a command line (after the binary); `--name` alone maps to "".
std::map<std::string, std::string> FlagValues(const std::vector<std::string>& command) {
  std::map<std::string, std::string> values;
  for (size_t i = 1; i < command.size(); ++i) {
    if (!absl::StartsWith(command[i], "--")) continue;
    std::pair<std::string, std::string> kv = absl::StrSplit(command[i].substr(2), '=');
    values[kv.first] = kv.second;
  }
  return values;
}

int ToPort(const std::string& s) {
  int port = 0;
  return absl::SimpleAtoi(s, &port) ? port : -1;
}

// Checks that `command` runs an installed binary with only flags it accepts; returns the
// binary's --port (or -1). `where` names the container in failure messages.
int CheckCommand(const std::vector<std::string>& command, const std::string& where) {
  const std::vector<std::string> installed = absl::StrSplit(CLASP_INSTALLED_BINARIES, ',');
  if (command.empty()) {
    ADD_FAILURE() << where << ": no command";
    return -1;
  }
  EXPECT_THAT(installed, ::testing::Contains(command[0]))
      << where << ": " << command[0] << " is not an installed binary";
  const std::set<std::string>& accepted = FlagsOf(command[0]);
  EXPECT_FALSE(accepted.empty()) << where << ": no flags read from " << command[0]
                                 << " --helpfull (is it built in " << BinDir() << "?)";
  for (size_t i = 1; i < command.size(); ++i) {
    EXPECT_TRUE(absl::StartsWith(command[i], "--")) << where << ": argument " << command[i];
    const std::string arg = command[i].substr(2);
    const std::string name = arg.substr(0, arg.find('='));
    const bool known = accepted.count(name) > 0 ||
                       (absl::StartsWith(name, "no") && accepted.count(name.substr(2)) > 0);
    EXPECT_TRUE(known) << where << ": " << command[0] << " has no flag --" << name;
  }
  const auto flags = FlagValues(command);
  auto port = flags.find("port");
  return port == flags.end() ? -1 : ToPort(port->second);
}

// An exec probe or healthcheck: clasp-health-probe on 127.0.0.1 at `port`.
void CheckProbeCommand(const std::vector<std::string>& command, int port,
                       const std::string& where) {
  ASSERT_FALSE(command.empty()) << where << ": empty probe command";
  EXPECT_EQ(command[0], "clasp-health-probe") << where << ": not a gRPC health probe";
  CheckCommand(command, where + " probe");
  const auto flags = FlagValues(command);
  ASSERT_TRUE(flags.count("addr")) << where << ": probe without --addr";
  EXPECT_EQ(flags.at("addr"), absl::StrCat("127.0.0.1:", port)) << where << ": probe address";
  if (flags.count("service")) {
    EXPECT_THAT(flags.at("service"), ::testing::MatchesRegex("clasp\\.v1\\.[A-Za-z]+Service"))
        << where;
  }
}

struct Doc {
  std::string file;
  YamlNode node;
};

std::vector<Doc> LoadDocs(const std::vector<std::string>& paths) {
  std::vector<Doc> docs;
  for (const std::string& path : paths) {
    absl::StatusOr<std::vector<YamlNode>> parsed = ParseYamlSubset(ReadFile(path), path);
    EXPECT_TRUE(parsed.ok()) << parsed.status();
    if (!parsed.ok()) continue;
    for (YamlNode& node : *parsed) docs.push_back({path, std::move(node)});
  }
  return docs;
}

std::vector<std::string> KubernetesFiles() {
  std::vector<std::string> files;
  for (const auto& entry : std::filesystem::directory_iterator(SourceDir() + "/deploy/k8s")) {
    const std::string ext = entry.path().extension().string();
    if (ext == ".yaml" || ext == ".yml") files.push_back(entry.path().string());
  }
  return files;
}

// The port of every address flag (`--x=NAME:PORT`) that names one of `ports`' services.
void CheckAddresses(const std::vector<std::string>& command,
                    const std::map<std::string, std::set<int>>& ports, const std::string& where) {
  static const std::regex address(R"(([a-z0-9-]+):([0-9]+))");
  for (const auto& [flag, value] : FlagValues(command)) {
    std::smatch m;
    if (!std::regex_match(value, m, address) || !ports.count(m[1].str())) continue;
    EXPECT_THAT(ports.at(m[1].str()), ::testing::Contains(ToPort(m[2].str())))
        << where << ": --" << flag << "=" << value << " is not a port of " << m[1].str();
  }
}

// Every containerPort is the value of one of the command's --*port flags.
void CheckFlagPorts(const std::vector<std::string>& command, const std::set<int>& ports,
                    const std::string& where) {
  std::set<int> flag_ports;
  for (const auto& [flag, value] : FlagValues(command)) {
    if (absl::EndsWith(flag, "port")) flag_ports.insert(ToPort(value));
  }
  for (int port : ports) {
    EXPECT_TRUE(flag_ports.count(port))
        << where << ": containerPort " << port << " is no --*port flag of the command";
  }
}

// ---- Kubernetes --------------------------------------------------------------------------

struct Workload {
  std::string name;
  const YamlNode* labels = nullptr;
  std::map<std::string, int> port_by_name;
  std::set<int> ports;
  std::vector<std::string> command;
};

void CheckK8sProbe(const YamlNode* probe, int grpc_port, const std::string& where) {
  ASSERT_NE(probe, nullptr) << where << ": missing";
  if (const YamlNode* grpc = probe->Find("grpc"); grpc != nullptr) {
    ASSERT_NE(grpc->Find("port"), nullptr) << where;
    EXPECT_EQ(ToPort(grpc->Find("port")->scalar), grpc_port) << where << ": grpc probe port";
    if (const YamlNode* service = grpc->Find("service"); service != nullptr) {
      EXPECT_THAT(service->scalar, ::testing::MatchesRegex("clasp\\.v1\\.[A-Za-z]+Service"))
          << where;
    }
    return;
  }
  const YamlNode* exec = probe->At({"exec", "command"});
  ASSERT_NE(exec, nullptr) << where << ": neither a grpc probe nor an exec of clasp-health-probe";
  CheckProbeCommand(exec->Strings(), grpc_port, where);
}

Workload CheckK8sContainer(const YamlNode& c, const std::string& where) {
  Workload w;
  EXPECT_EQ(c.Find("args"), nullptr) << where << ": flags belong in command";
  EXPECT_NE(c.Find("image"), nullptr) << where;
  if (c.Find("image") != nullptr) {
    EXPECT_EQ(c.Find("image")->scalar, kImage) << where;
  }
  // A :latest image is pulled Always by default: a locally loaded image must not be.
  const YamlNode* pull = c.Find("imagePullPolicy");
  EXPECT_TRUE(pull != nullptr && (pull->scalar == "IfNotPresent" || pull->scalar == "Never"))
      << where << ": imagePullPolicy";
  w.command =
      c.Find("command") != nullptr ? c.Find("command")->Strings() : std::vector<std::string>{};
  const int grpc_port = CheckCommand(w.command, where);
  EXPECT_GT(grpc_port, 0) << where << ": no --port";
  const YamlNode* ports = c.Find("ports");
  EXPECT_TRUE(ports != nullptr && ports->is_seq()) << where << ": no ports";
  for (const YamlNode& p : ports != nullptr ? ports->seq : std::vector<YamlNode>{}) {
    const int port = p.Find("containerPort") ? ToPort(p.Find("containerPort")->scalar) : -1;
    w.ports.insert(port);
    if (const YamlNode* name = p.Find("name"); name != nullptr) w.port_by_name[name->scalar] = port;
  }
  EXPECT_EQ(w.port_by_name.count("grpc") ? w.port_by_name["grpc"] : -1, grpc_port)
      << where << ": the port named grpc is not --port";
  CheckFlagPorts(w.command, w.ports, where);
  CheckK8sProbe(c.Find("readinessProbe"), grpc_port, where + " readinessProbe");
  CheckK8sProbe(c.Find("livenessProbe"), grpc_port, where + " livenessProbe");
  if (c.Find("startupProbe") != nullptr) {
    CheckK8sProbe(c.Find("startupProbe"), grpc_port, where + " startupProbe");
  }
  return w;
}

std::vector<Workload> CheckK8sWorkload(const Doc& doc) {
  const std::string name = doc.node.At({"metadata", "name"}) != nullptr
                               ? doc.node.At({"metadata", "name"})->scalar
                               : std::string("?");
  const std::string where = absl::StrCat(doc.file, ": ", doc.node.Find("kind")->scalar, " ", name);
  const YamlNode* template_spec = doc.node.At({"spec", "template"});
  const YamlNode* containers = doc.node.At({"spec", "template", "spec", "containers"});
  EXPECT_TRUE(template_spec != nullptr && containers != nullptr && containers->is_seq()) << where;
  if (template_spec == nullptr || containers == nullptr) return {};
  std::vector<Workload> out;
  for (const YamlNode& c : containers->seq) {
    Workload w = CheckK8sContainer(
        c, where + " container " + (c.Find("name") ? c.Find("name")->scalar : "?"));
    w.name = name;
    w.labels = template_spec->At({"metadata", "labels"});
    out.push_back(std::move(w));
  }
  // The selector picks the template's own labels.
  const YamlNode* selector = doc.node.At({"spec", "selector", "matchLabels"});
  EXPECT_NE(selector, nullptr) << where;
  for (const YamlNode& v : selector != nullptr ? selector->map : std::vector<YamlNode>{}) {
    const std::string& k = v.key;
    const YamlNode* label =
        out.empty() || out[0].labels == nullptr ? nullptr : out[0].labels->Find(k);
    EXPECT_TRUE(label != nullptr && label->scalar == v.scalar) << where << ": selector " << k;
  }
  return out;
}

bool Selects(const YamlNode& selector, const Workload& w) {
  if (w.labels == nullptr || selector.map.empty()) return false;
  for (const YamlNode& v : selector.map) {
    const YamlNode* label = w.labels->Find(v.key);
    if (label == nullptr || label->scalar != v.scalar) return false;
  }
  return true;
}

// A Service selects a workload and targets its ports; returns its name's ports.
std::set<int> CheckK8sService(const Doc& doc, const std::vector<Workload>& workloads) {
  const std::string where = doc.file + ": Service " + doc.node.At({"metadata", "name"})->scalar;
  const YamlNode* selector = doc.node.At({"spec", "selector"});
  const Workload* target = nullptr;
  for (const Workload& w : workloads) {
    if (selector != nullptr && Selects(*selector, w)) target = &w;
  }
  EXPECT_NE(target, nullptr) << where << ": selects no workload";
  std::set<int> ports;
  const YamlNode* list = doc.node.At({"spec", "ports"});
  for (const YamlNode& p : list != nullptr ? list->seq : std::vector<YamlNode>{}) {
    ports.insert(p.Find("port") ? ToPort(p.Find("port")->scalar) : -1);
    const YamlNode* tp = p.Find("targetPort");
    if (tp == nullptr || target == nullptr) continue;
    const int number = ToPort(tp->scalar);
    const bool found =
        number > 0 ? target->ports.count(number) > 0 : target->port_by_name.count(tp->scalar) > 0;
    EXPECT_TRUE(found) << where << ": targetPort " << tp->scalar << " is no port of "
                       << target->name;
  }
  EXPECT_FALSE(ports.empty()) << where << ": no ports";
  return ports;
}

TEST(KubernetesManifestTest, WorkloadsServicesAndProbesMatchTheBinaries) {
  const std::vector<Doc> docs = LoadDocs(KubernetesFiles());
  ASSERT_FALSE(docs.empty());
  std::vector<Workload> workloads;
  std::vector<const Doc*> service_docs;
  for (const Doc& doc : docs) {
    const YamlNode* kind = doc.node.Find("kind");
    ASSERT_NE(kind, nullptr) << doc.file << ": a document without kind";
    EXPECT_NE(doc.node.Find("apiVersion"), nullptr) << doc.file;
    if (kind->scalar == "Deployment" || kind->scalar == "StatefulSet") {
      for (Workload& w : CheckK8sWorkload(doc)) workloads.push_back(std::move(w));
    } else if (kind->scalar == "Service") {
      service_docs.push_back(&doc);
    }
  }
  std::map<std::string, std::set<int>> service_ports;
  for (const Doc* doc : service_docs) {
    service_ports[doc->node.At({"metadata", "name"})->scalar] = CheckK8sService(*doc, workloads);
  }
  EXPECT_GE(workloads.size(), 6u);
  for (const Workload& w : workloads) CheckAddresses(w.command, service_ports, w.name);
}

// Indexed Jobs (the data engine, deploy/k8s/clasp-data-job.yaml): pod i runs shard
// $JOB_COMPLETION_INDEX of `completions` shards, writing to a mounted volume.
TEST(KubernetesManifestTest, IndexedJobsRunOneShardPerIndex) {
  int jobs = 0;
  for (const Doc& doc : LoadDocs(KubernetesFiles())) {
    const YamlNode* kind = doc.node.Find("kind");
    if (kind == nullptr || kind->scalar != "Job") continue;
    ++jobs;
    const std::string where = doc.file + ": Job " + doc.node.At({"metadata", "name"})->scalar;
    const YamlNode* mode = doc.node.At({"spec", "completionMode"});
    EXPECT_TRUE(mode != nullptr && mode->scalar == "Indexed") << where;
    const YamlNode* completions = doc.node.At({"spec", "completions"});
    ASSERT_NE(completions, nullptr) << where;
    const YamlNode* restart = doc.node.At({"spec", "template", "spec", "restartPolicy"});
    EXPECT_TRUE(restart != nullptr &&
                (restart->scalar == "OnFailure" || restart->scalar == "Never"))
        << where;
    const YamlNode* containers = doc.node.At({"spec", "template", "spec", "containers"});
    ASSERT_TRUE(containers != nullptr && containers->is_seq()) << where;
    for (const YamlNode& c : containers->seq) {
      ASSERT_NE(c.Find("image"), nullptr) << where;
      EXPECT_EQ(c.Find("image")->scalar, kImage) << where;
      ASSERT_NE(c.Find("command"), nullptr) << where;
      std::vector<std::string> command = c.Find("command")->Strings();
      ASSERT_GE(command.size(), 2u) << where;
      // clasp-data's subcommand, then flags only.
      EXPECT_EQ(command[1], "generate") << where;
      command.erase(command.begin() + 1);
      CheckCommand(command, where);
      const auto flags = FlagValues(command);
      EXPECT_EQ(flags.count("shard_env") ? flags.at("shard_env") : "", "JOB_COMPLETION_INDEX")
          << where;
      EXPECT_EQ(flags.count("num_shards") ? flags.at("num_shards") : "", completions->scalar)
          << where << ": --num_shards is not the Job's completions";
      bool mounted = false;
      const YamlNode* mounts = c.Find("volumeMounts");
      for (const YamlNode& m : mounts != nullptr ? mounts->seq : std::vector<YamlNode>{}) {
        const YamlNode* path = m.Find("mountPath");
        mounted |= path != nullptr && flags.count("out") &&
                   absl::StartsWith(flags.at("out"), path->scalar + "/");
      }
      EXPECT_TRUE(mounted) << where << ": --out is not on a mounted volume";
    }
  }
  EXPECT_GE(jobs, 1);
}

// ---- compose -----------------------------------------------------------------------------

TEST(ComposeFileTest, ServicesHealthchecksAndPortsMatchTheBinaries) {
  const std::string path = SourceDir() + "/deploy/docker-compose.yml";
  const std::vector<Doc> docs = LoadDocs({path});
  ASSERT_EQ(docs.size(), 1u);
  const YamlNode* services = docs[0].node.Find("services");
  ASSERT_TRUE(services != nullptr && services->is_map());
  std::map<std::string, std::set<int>> port_of;
  for (const YamlNode& svc : services->map) {
    const std::string& name = svc.key;
    const std::string where = path + ": " + name;
    ASSERT_NE(svc.Find("image"), nullptr) << where;
    EXPECT_EQ(Interpolate(svc.Find("image")->scalar), kImage) << where;
    ASSERT_NE(svc.Find("command"), nullptr) << where;
    const std::vector<std::string> command = svc.Find("command")->Strings();
    const int port = CheckCommand(command, where);
    EXPECT_GT(port, 0) << where << ": no --port";
    port_of[name] = {port};
    const YamlNode* test = svc.At({"healthcheck", "test"});
    ASSERT_NE(test, nullptr) << where << ": no healthcheck";
    std::vector<std::string> probe = test->Strings();
    ASSERT_FALSE(probe.empty()) << where;
    EXPECT_EQ(probe[0], "CMD") << where << ": exec form expected";
    probe.erase(probe.begin());
    CheckProbeCommand(probe, port, where + " healthcheck");
    // Published ports: on loopback only, to the service's --port.
    for (const std::string& mapping :
         svc.Find("ports") ? svc.Find("ports")->Strings() : std::vector<std::string>{}) {
      const std::vector<std::string> parts = absl::StrSplit(Interpolate(mapping), ':');
      ASSERT_EQ(parts.size(), 3u) << where << ": " << mapping;
      EXPECT_EQ(parts[0], "127.0.0.1") << where << ": published beyond loopback";
      EXPECT_EQ(ToPort(parts[2]), port) << where << ": " << mapping;
    }
  }
  for (const YamlNode& svc : services->map) {
    const std::string& name = svc.key;
    CheckAddresses(svc.Find("command")->Strings(), port_of, path + ": " + name);
    for (const YamlNode& dep :
         svc.Find("depends_on") ? svc.Find("depends_on")->map : std::vector<YamlNode>{}) {
      EXPECT_TRUE(port_of.count(dep.key)) << name << " depends on unknown " << dep.key;
    }
  }
  EXPECT_EQ(port_of.size(), 6u);
}

// ---- the parser --------------------------------------------------------------------------

TEST(YamlSubsetTest, ParsesTheConstructsDeployUses) {
  const std::string text =
      "# comment\n"
      "base: &b\n  image: x  # trailing\n  keep: 1\n"
      "svc:\n  <<: *b\n  image: y\n  cmd: [\"a\", \"--p=1\",\n        'b']\n"
      "  list:\n    - name: n\n      ports: [{containerPort: 5, name: grpc}]\n    - plain\n"
      "---\nkind: Service\n";
  absl::StatusOr<std::vector<YamlNode>> docs = ParseYamlSubset(text, "t.yaml");
  ASSERT_TRUE(docs.ok()) << docs.status();
  ASSERT_EQ(docs->size(), 2u);
  const YamlNode& svc = *(*docs)[0].Find("svc");
  EXPECT_EQ(svc.Find("image")->scalar, "y");
  EXPECT_EQ(svc.Find("keep")->scalar, "1");
  EXPECT_THAT(svc.Find("cmd")->Strings(), ::testing::ElementsAre("a", "--p=1", "b"));
  const YamlNode& list = *svc.Find("list");
  ASSERT_EQ(list.seq.size(), 2u);
  EXPECT_EQ(list.seq[0].Find("name")->scalar, "n");
  EXPECT_EQ(list.seq[0].Find("ports")->seq[0].Find("containerPort")->scalar, "5");
  EXPECT_EQ(list.seq[1].scalar, "plain");
  EXPECT_EQ((*docs)[1].Find("kind")->scalar, "Service");
}

TEST(YamlSubsetTest, RejectsWhatItDoesNotSupport) {
  EXPECT_FALSE(ParseYamlSubset("a: |\n  text\n", "t").ok());
  EXPECT_FALSE(ParseYamlSubset("a: [1, 2\n", "t").ok());
  EXPECT_FALSE(ParseYamlSubset("a: 1\n   b: 2\n", "t").ok());
  EXPECT_FALSE(ParseYamlSubset("a: *nothing\n", "t").ok());
}

}  // namespace
}  // namespace clasp::testing
