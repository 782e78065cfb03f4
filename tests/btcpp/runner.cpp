// A tiny BehaviorTree.CPP 4 runner for the conformance test (tests/test_btcpp_conformance.py).
//
//   runner MANIFEST --xsd                      print the XSD of a factory with the skills registered
//   runner MANIFEST TREE.xml TICKS MAX_TICKS   load TREE.xml, tick it, log each leaf start
//
// MANIFEST: one port per line, tab-separated: skill, port, input|output, type
// (str|float|int|bool|list[float]|list[str]), required|default|optional, default text.
// Every skill becomes a StatefulActionNode that reads all its input ports (so BT.CPP checks the
// remapping and converts the value), takes TICKS ticks, writes its outputs and succeeds, like
// pbd-bt's MockWorld. Output on stdout: "START <name>" per leaf start, then "STATUS <status>".
// Exit: 0 success, 1 failure or out of ticks, 3 exception (message on stderr).
#include <behaviortree_cpp/bt_factory.h>
#include <behaviortree_cpp/xml_parsing.h>

#include <fstream>
#include <iostream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

namespace
{
struct PortDecl
{
  std::string name, direction, type, mode, def;
};

std::vector<std::string> split(const std::string& line, char sep)
{
  std::vector<std::string> out;
  std::string item;
  std::istringstream in(line);
  while(std::getline(in, item, sep))
  {
    out.push_back(item);
  }
  return out;
}

template <typename T>
std::pair<std::string, BT::PortInfo> makePort(const PortDecl& p)
{
  if(p.direction == "output")
  {
    // BT.CPP convention "{=}": a port not remapped writes the entry of its own name
    return BT::OutputPort<T>(p.name, "{=}", "");
  }
  if(p.mode == "required")
  {
    return BT::InputPort<T>(p.name, "");
  }
  return BT::InputPort<T>(p.name, std::string(p.def), "");
}

std::pair<std::string, BT::PortInfo> port(const PortDecl& p)
{
  if(p.type == "float")
    return makePort<double>(p);
  if(p.type == "int")
    return makePort<int>(p);
  if(p.type == "bool")
    return makePort<bool>(p);
  if(p.type == "list[float]")
    return makePort<std::vector<double>>(p);
  if(p.type == "list[str]")
    return makePort<std::vector<std::string>>(p);
  return makePort<std::string>(p);
}

class Leaf : public BT::StatefulActionNode
{
public:
  Leaf(const std::string& name, const BT::NodeConfig& config, std::vector<PortDecl> ports,
       int ticks)
    : BT::StatefulActionNode(name, config), ports_(std::move(ports)), ticks_(ticks)
  {}

  BT::NodeStatus onStart() override
  {
    std::cout << "START " << name() << std::endl;
    for(const auto& p : ports_)
    {
      if(p.direction == "input")
      {
        read(p);
      }
    }
    count_ = 1;
    return count_ >= ticks_ ? finish() : BT::NodeStatus::RUNNING;
  }

  BT::NodeStatus onRunning() override
  {
    return ++count_ >= ticks_ ? finish() : BT::NodeStatus::RUNNING;
  }

  void onHalted() override
  {
    std::cout << "HALT " << name() << std::endl;
  }

private:
  template <typename T>
  void readAs(const PortDecl& p)
  {
    auto it = config().input_ports.find(p.name);
    if(p.mode == "optional" && (it == config().input_ports.end() || it->second.empty()))
    {
      return;  // an optional port without a value
    }
    auto value = getInput<T>(p.name);
    if(!value)
    {
      throw BT::RuntimeError("node ", name(), ": port ", p.name, ": ", value.error());
    }
  }

  void read(const PortDecl& p)
  {
    if(p.type == "float")
      readAs<double>(p);
    else if(p.type == "int")
      readAs<int>(p);
    else if(p.type == "bool")
      readAs<bool>(p);
    else if(p.type == "list[float]")
      readAs<std::vector<double>>(p);
    else if(p.type == "list[str]")
      readAs<std::vector<std::string>>(p);
    else
      readAs<std::string>(p);
  }

  BT::NodeStatus finish()
  {
    for(const auto& p : ports_)
    {
      if(p.direction != "output")
        continue;
      BT::Result res;
      if(p.type == "list[float]")
        res = setOutput(p.name, std::vector<double>{ 0.5, 0.0, 0.1, 1.0, 0.0, 0.0, 0.0 });
      else if(p.type == "float")
        res = setOutput(p.name, 0.0);
      else
        res = setOutput(p.name, std::string("out"));
      if(!res)
        throw BT::RuntimeError("node ", name(), ": output ", p.name, ": ", res.error());
    }
    return BT::NodeStatus::SUCCESS;
  }

  std::vector<PortDecl> ports_;
  int ticks_;
  int count_ = 0;
};
}  // namespace

int main(int argc, char** argv)
{
  if(argc < 3)
  {
    std::cerr << "usage: runner MANIFEST --xsd | runner MANIFEST TREE.xml TICKS MAX_TICKS\n";
    return 2;
  }
  try
  {
    std::map<std::string, std::vector<PortDecl>> skills;
    std::ifstream manifest(argv[1]);
    std::string line;
    while(std::getline(manifest, line))
    {
      auto f = split(line, '\t');
      if(f.size() < 5)
        continue;
      skills[f[0]].push_back({ f[1], f[2], f[3], f[4], f.size() > 5 ? f[5] : "" });
    }
    const int ticks = argc > 3 ? std::stoi(argv[3]) : 3;
    const int max_ticks = argc > 4 ? std::stoi(argv[4]) : 1000;
    BT::BehaviorTreeFactory factory;
    for(const auto& [skill, ports] : skills)
    {
      BT::PortsList list;
      for(const auto& p : ports)
        list.insert(port(p));
      BT::TreeNodeManifest manifest_entry;
      manifest_entry.type = BT::NodeType::ACTION;
      manifest_entry.registration_ID = skill;
      manifest_entry.ports = list;
      auto decls = ports;
      factory.registerBuilder(manifest_entry,
                              [decls, ticks](const std::string& name, const BT::NodeConfig& cfg) {
                                return std::make_unique<Leaf>(name, cfg, decls, ticks);
                              });
    }
    if(std::string(argv[2]) == "--xsd")
    {
      std::cout << BT::writeTreeXSD(factory) << std::endl;
      return 0;
    }
    std::ifstream file(argv[2]);
    std::stringstream text;
    text << file.rdbuf();
    auto tree = factory.createTreeFromText(text.str());
    BT::NodeStatus status = BT::NodeStatus::IDLE;
    int n = 0;
    for(n = 0; n < max_ticks; n++)
    {
      status = tree.tickExactlyOnce();
      if(status == BT::NodeStatus::SUCCESS || status == BT::NodeStatus::FAILURE)
        break;
    }
    std::cout << "STATUS " << BT::toStr(status) << " TICKS " << (n + 1) << std::endl;
    return status == BT::NodeStatus::SUCCESS ? 0 : 1;
  }
  catch(const std::exception& exc)
  {
    std::cerr << "BT.CPP: " << exc.what() << std::endl;
    return 3;
  }
}
